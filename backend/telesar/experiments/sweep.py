"""Sweeps: a grid of contact runs (telesar.experiments.stability) -> a table and plots.

A spec (JSON or TOML file, or inline JSON) gives lists; the grid is their product:
    {"laws": ["symmetric", "impedance"], "tools": ["none", "tdpa"],
     "delays_ms": [0, 100, 200], "walls": ["paper", "stiff"],
     "gains": {"M": [6], "B": [19.6], "K": [19.6, 300]},
     "network": {"jitter_ms": 0}, "duration": 3.5}
Gains set the rig's axis (the x-translation entry) of the law's parameters: the impedance
law's M, B, K [kg, N s/m, N/m]; the position servos' Kp = K and Kv = B (M does not apply:
those rows are not repeated). Wave variables run only with the position-force law.
Backends (telesar.experiments.parallel): "local" (processes on this machine), "dask" or
"ray" (a cluster at `address`, or a local one started for the sweep). Results come back in
grid order whatever the order the runs finish in.
"""

from __future__ import annotations

import itertools
import json
import math
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from telesar.control import registry
from telesar.control.passivity import POSITION_FORCE, TOOLS
from telesar.errors import ParameterError
from telesar.experiments import parallel
from telesar.experiments.stability import DURATION, WALLS, RunSpec, contact_run

BACKENDS = parallel.BACKENDS
COLUMNS = (
    "law",
    "tool",
    "delay_ms",
    "wall",
    "M",
    "B",
    "K",
    "stable",
    "peak_force_N",
    "rms_force_N",
    "force_presentation_rms_N",
    "tracking_rms_m",
    "energy_generated_J",
    "reversals",
    "faulted",
)
_KEYS = {"laws", "tools", "delays_ms", "walls", "gains", "network", "duration"}


def load_spec(text_or_path: str) -> dict[str, Any]:
    """A spec from a .json / .toml file, or inline JSON."""
    p = Path(text_or_path)
    if p.suffix in (".json", ".toml") and p.is_file():
        raw = p.read_text()
        spec = tomllib.loads(raw) if p.suffix == ".toml" else json.loads(raw)
    else:
        try:
            spec = json.loads(text_or_path)
        except json.JSONDecodeError as exc:
            raise ParameterError("spec", f"not a .json/.toml file nor inline JSON ({exc})") from None
    if not isinstance(spec, dict):
        raise ParameterError("spec", "expected an object", ", ".join(sorted(_KEYS)))
    unknown = set(spec) - _KEYS
    if unknown:
        raise ParameterError(sorted(unknown)[0], "unknown sweep field", ", ".join(sorted(_KEYS)))
    return spec


def _list(spec: dict[str, Any], key: str, default: list[Any]) -> list[Any]:
    v = spec.get(key, default)
    if not isinstance(v, list) or not v:
        raise ParameterError(key, f"{v!r} is not a non-empty list")
    return v


def grid(spec: dict[str, Any]) -> list[RunSpec]:
    """The runs of a spec, in grid order (laws, tools, gains, delays, walls)."""
    laws = _list(spec, "laws", registry.names())
    tools = _list(spec, "tools", ["none", "tdpa"])
    delays = _list(spec, "delays_ms", [0, 100])
    walls = _list(spec, "walls", ["paper"])
    gains = spec.get("gains", {})
    if not isinstance(gains, dict) or set(gains) - {"M", "B", "K"}:
        raise ParameterError("gains", f"{gains!r}", 'an object with lists "M", "B", "K"')
    duration = spec.get("duration", DURATION)
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not 0.05 <= duration <= 60:
        raise ParameterError("duration", f"{duration!r}", "0.05 <= duration <= 60 s")
    network = spec.get("network", {})
    for w in walls:
        if w not in WALLS:
            raise ParameterError("walls", f"unknown wall {w!r}", ", ".join(WALLS))
    for t in tools:
        if t not in TOOLS:
            raise ParameterError("tools", f"unknown tool {t!r}", ", ".join(TOOLS))
    runs: list[RunSpec] = []
    for law in laws:
        defaults = registry.load(law).defaults()
        names = [n for n in ("M", "B", "K") if n in gains]
        combos = list(itertools.product(*[_list(gains, n, []) for n in names])) if names else [()]
        seen: set[tuple[Any, ...]] = set()
        for tool in tools:
            if tool == "wave" and law not in POSITION_FORCE:
                continue
            for combo in combos:
                params: dict[str, list[float]] = {}
                for n, v in zip(names, combo, strict=True):
                    target = n if n in defaults else {"K": "Kp", "B": "Kv"}.get(n)
                    if target is None or target not in defaults:
                        continue
                    vec = defaults[target].tolist()
                    vec[0] = float(v)
                    params[target] = vec
                key = (tool, json.dumps(params, sort_keys=True))
                if key in seen:
                    continue
                seen.add(key)
                registry.load(law).validate(params)  # a bad gain fails before any run
                for d in delays:
                    for w in walls:
                        runs.append(
                            RunSpec(
                                law=law,
                                tool=tool,
                                delay_ms=float(d),
                                wall=w,
                                params=params,
                                network=dict(network),
                                duration=float(duration),
                            )
                        )
    return runs


def _row(spec: RunSpec, r: dict[str, Any]) -> dict[str, Any]:
    p = spec.params
    law = registry.load(spec.law).defaults()

    def first(*names: str) -> float:
        """The rig-axis entry of the first of `names` the law has (the run's, or its default)."""
        for n in names:
            if n in p:
                return float(p[n][0])
            if n in law:
                return float(law[n][0])
        return math.nan

    m, b, k = first("M"), first("B", "Kv"), first("K", "Kp")
    out = {key: r.get(key) for key in COLUMNS}
    out.update({"M": float(m), "B": float(b), "K": float(k)})
    out["faulted"] = r["faulted"] or ""
    return out


def run(
    runs: list[RunSpec],
    backend: str = "local",
    address: str | None = None,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Run the grid on `backend` (parallel.completed); rows in grid order.
    `progress(done, total)` after each run."""
    results: list[dict[str, Any] | None] = [None] * len(runs)
    finished = parallel.completed(contact_run, runs, backend, address, workers or 0)
    for done, (i, r) in enumerate(finished, start=1):
        results[i] = r
        if progress is not None:
            progress(done, len(runs))
    return [_row(s, r) for s, r in zip(runs, results, strict=True) if r is not None]


def write_table(rows: list[dict[str, Any]], path: Path) -> Path:
    """Parquet (pyarrow) for .parquet, else CSV."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.Table.from_pylist(rows), path)
    else:
        import csv

        with path.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(COLUMNS))
            w.writeheader()
            w.writerows(rows)
    return path


def _label(r: dict[str, Any]) -> str:
    m = "" if math.isnan(r["M"]) else f" M{r['M']:g}"
    return f"{r['law']}/{r['tool']}{m} B{r['B']:g} K{r['K']:g}"


def write_plots(rows: list[dict[str, Any]], out_dir: Path) -> list[Path]:
    """stability.png: the fraction of walls stable per (law/tool/gains, delay);
    force_vs_delay.png: peak F_e [N] vs round-trip delay per law/tool/gains (mean over walls)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    out_dir.mkdir(parents=True, exist_ok=True)
    labels = sorted({_label(r) for r in rows})
    delays = sorted({r["delay_ms"] for r in rows})
    frac = np.full((len(labels), len(delays)), np.nan)
    peak = np.full((len(labels), len(delays)), np.nan)
    for i, lab in enumerate(labels):
        for j, d in enumerate(delays):
            cell = [r for r in rows if _label(r) == lab and r["delay_ms"] == d]
            if cell:
                frac[i, j] = np.mean([bool(r["stable"]) for r in cell])
                peak[i, j] = np.mean([r["peak_force_N"] for r in cell])
    fig, ax = plt.subplots(figsize=(2 + 0.9 * len(delays), 1 + 0.35 * len(labels)))
    im = ax.imshow(frac, cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
    ax.set_xticks(range(len(delays)), [f"{d:g}" for d in delays])
    ax.set_yticks(range(len(labels)), labels, fontsize=7)
    ax.set_xlabel("round-trip delay [ms]")
    fig.colorbar(im, ax=ax, label="fraction of walls stable")
    fig.tight_layout()
    heat = out_dir / "stability.png"
    fig.savefig(heat, dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, lab in enumerate(labels):
        ax.plot(delays, peak[i], marker="o", label=lab)
    ax.set_xlabel("round-trip delay [ms]")
    ax.set_ylabel("peak F_e [N] (mean over walls)")
    ax.set_yscale("log")
    ax.legend(fontsize=6)
    fig.tight_layout()
    force = out_dir / "force_vs_delay.png"
    fig.savefig(force, dpi=110)
    plt.close(fig)
    return [heat, force]


def print_progress(done: int, total: int) -> None:
    sys.stderr.write(f"\rsweep: {done}/{total} runs")
    if done == total:
        sys.stderr.write("\n")
    sys.stderr.flush()
