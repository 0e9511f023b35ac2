"""Sweep throughput: contact runs per second on local processes and on a local Dask
cluster (`--json`: one JSON object). Default: a 20-run grid of 0.5 s runs per backend."""

from __future__ import annotations

import argparse
import json
import os
import time

from telesar.experiments import sweep


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=20, help="grid size per backend (rounded to 2 x 2 x n)")
    ap.add_argument("--duration", type=float, default=0.5, help="sim time per run [s]")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    n = max(1, args.runs // 4)
    spec = {
        "laws": ["symmetric", "impedance"],
        "tools": ["none", "tdpa"],
        "delays_ms": [20.0 * i for i in range(n)],
        "duration": args.duration,
    }
    runs = sweep.grid(spec)
    out: dict[str, object] = {"runs": len(runs), "duration_s": args.duration, "workers": args.workers}
    for backend in ("local", "dask"):
        if backend == "dask":
            from distributed import LocalCluster

            cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True)
            address = cluster.scheduler_address
        t0 = time.perf_counter()
        sweep.run(runs, backend, address if backend == "dask" else None, args.workers)
        dt = time.perf_counter() - t0
        if backend == "dask":
            cluster.close()
        out[f"{backend}_runs_per_s"] = round(len(runs) / dt, 3)
    out["runs_per_s"] = {"local": out["local_runs_per_s"], "dask": out["dask_runs_per_s"]}
    print(json.dumps(out) if args.json else "\n".join(f"{k}: {v}" for k, v in out.items()))


if __name__ == "__main__":
    main()
