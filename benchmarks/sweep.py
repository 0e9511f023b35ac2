"""Sweep throughput: contact runs per second on local processes, on a local Dask cluster and
on a local Ray cluster (`--json`: one JSON object). Default: a 20-run grid of 0.5 s runs per
backend. Each cluster is started before its clock starts (`*_start_s` says how long that
took); the rate includes what every sweep on it pays, shown apart as `*_first_s` (the time
to the first result: for Ray, connecting, shipping telesar and starting the job's workers).
`--repeat N` runs the backends in turn N times and reports the medians (the load of a
shared machine changes within seconds)."""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "support"))
from ray_head import LOOPBACK, ray_head

from telesar.experiments import sweep

BACKENDS = ("local", "dask", "ray")


@contextmanager
def _cluster(backend: str, workers: int) -> Iterator[str | None]:
    """The address to sweep on (None: local processes)."""
    if backend == "local":
        yield None
    elif backend == "dask":
        from distributed import LocalCluster

        with LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0"
        ) as cluster:
            yield cluster.scheduler_address
    else:
        os.environ.update(LOOPBACK)  # before ray is imported: the cluster is on the loopback
        with ray_head(num_cpus=workers) as head:
            yield head.address


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=20, help="grid size per backend (rounded to 2 x 2 x n)")
    ap.add_argument("--duration", type=float, default=0.5, help="sim time per run [s]")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--backends", default=",".join(BACKENDS), help="comma-separated, of local,dask,ray")
    ap.add_argument("--repeat", type=int, default=1, help="rounds over the backends (medians)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    unknown = set(args.backends.split(",")) - set(BACKENDS)
    if unknown:
        ap.error(f"--backends: unknown {', '.join(sorted(unknown))} (allowed: {', '.join(BACKENDS)})")
    n = max(1, args.runs // 4)
    spec = {
        "laws": ["symmetric", "impedance"],
        "tools": ["none", "tdpa"],
        "delays_ms": [20.0 * i for i in range(n)],
        "duration": args.duration,
    }
    runs = sweep.grid(spec)
    out: dict[str, object] = {
        "runs": len(runs),
        "duration_s": args.duration,
        "workers": args.workers,
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
    rates: dict[str, list[float]] = {}
    firsts: dict[str, list[float]] = {}
    for _ in range(args.repeat):
        for backend in args.backends.split(","):
            t0 = time.perf_counter()
            with _cluster(backend, args.workers) as address:
                if backend != "local":
                    out[f"{backend}_start_s"] = round(time.perf_counter() - t0, 2)
                first: list[float] = []
                t1 = time.perf_counter()

                def progress(done: int, total: int, t1: float = t1, first: list[float] = first) -> None:
                    if done == 1:
                        first.append(time.perf_counter() - t1)

                sweep.run(runs, backend, address, args.workers, progress)
                rates.setdefault(backend, []).append(len(runs) / (time.perf_counter() - t1))
                firsts.setdefault(backend, []).extend(first)
    for backend in rates:
        out[f"{backend}_first_s"] = round(statistics.median(firsts[backend]), 2)
        out[f"{backend}_runs_per_s"] = round(statistics.median(rates[backend]), 3)
    rates_out = {b: out[f"{b}_runs_per_s"] for b in rates}
    out["runs_per_s"] = rates_out
    out["load_average_1min_end"] = round(os.getloadavg()[0], 2)
    print(json.dumps(out) if args.json else "\n".join(f"{k}: {v}" for k, v in out.items()))


if __name__ == "__main__":
    main()
