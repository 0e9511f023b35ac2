"""The paper's figures as we reproduce them, from experiment results (PNG, SVG, CSV).

One figure per paper figure: E1 -> Figs. 17-19 (force on the operator, one panel per law),
E2 -> Fig. 20, E3 -> Fig. 21, E4 -> Table 7 (overshoot bars beside the paper's, and the
wrist traces), E5 -> Fig. 23. (Fig. 22 is a photograph of the set-up: nothing to plot.)
Each panel shows our series; the paper's claim stands beside it: its numbers as dashed
lines or bars where it gives numbers (E3, Table 7), its words in the panel otherwise.

Per-law panels share one y-scale, robust to impact spikes: the limits are the 1st and 99th
percentiles of every plotted sample of the figure, widened by 10 % (and to include 0), so
a short contact spike does not squash the rest; samples beyond the limits are clipped at
the axis and counted in the panel ("n samples beyond the axis, |peak| X").

`remember(result)` keeps the latest result of each experiment (the console's figures);
reading the results: `telesar.experiments.figure_data`.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from telesar.experiments.figure_data import (
    Result,
    paper_grades,
    paper_words,
    runs,
    unit_of,
)

Array = np.ndarray

#: Percentile [%] of the plotted samples that sets each end of a shared y-scale.
ROBUST_PERCENTILE = 99.0
#: Colours of F_o (operator, orange) and F_e (environment, blue), as in the live plots.
COLORS = {"F_o": "#d55e00", "F_e": "#0072b2"}
_PALETTE = ("#d55e00", "#0072b2", "#009e73", "#cc79a7", "#e69f00", "#56b4e9")
FORMATS = ("png", "svg")


@dataclass(frozen=True)
class Line:
    key: str  # series name in the result (its unit suffix, e.g. F_o_N, is optional)
    label: str
    color: str | None = None  # None: by position in the palette

    def find(self, signals: dict[str, Any]) -> str | None:
        """The name this line has in `signals` (with or without its unit suffix)."""
        base = self.key.rsplit("_", 1)[0] if unit_of(self.key) else self.key
        return next((k for k in (self.key, base) if k in signals), None)


@dataclass(frozen=True)
class Figure:
    """A per-law figure: one panel per law, the same lines in each."""

    name: str  # file stem
    title: str
    lines: tuple[Line, ...]
    ylabel: str
    claim: Callable[[Result, str], str]  # the paper's claim for a panel, in words


def _table6(result: Result, law: str) -> str:
    t6 = paper_grades(result, law)
    ours = result.get("metrics", {}).get(law, {})
    paper = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in t6.items())
    mine = (
        f"ours: following rms {ours.get('following_rms_error', float('nan')):.3g} rad, "
        f"F_o peak {ours.get('operational_force_peak_N', float('nan')):.3g} N, "
        f"presentation error {ours.get('force_presentation_error', float('nan')):.3g}"
    )
    return f"paper (Table 6): {paper}\n{mine}"


def _words(result: Result, law: str) -> str:
    said = paper_words(result, law)
    ours = result.get("metrics", {}).get(law, {})
    mine = (
        f"ours: |F_o| rms {ours.get('operational_force_rms_N', float('nan')):.3g} N, "
        f"|F_e| rms {ours.get('wall_force_rms_N', float('nan')):.3g} N, "
        f"|F_o - F_e| rms {ours.get('force_tracking_rms_N', float('nan')):.3g} N"
    )
    return (f"paper: {said}\n" if isinstance(said, str) else "paper: (no statement for this law)\n") + mine


def _e3_claim(result: Result, law: str) -> str:
    paper = result.get("paper", {}).get(law, {})
    ours = result.get("metrics", {}).get(law, {})
    return (
        f"peak |F_o| without -> with 0.5 kg: paper {paper.get('without_weight_N')} -> {paper.get('with_weight_N')} N "
        f"(dashed), ours {ours.get('without_weight_N')} -> {ours.get('with_weight_N')} N (dotted)"
    )


_FORCES = (Line("F_o_N", "F_o (operator)", COLORS["F_o"]), Line("F_e_N", "F_e (environment)", COLORS["F_e"]))
_MAGNITUDES = (Line("F_o_N", "|F_o| (operator)", COLORS["F_o"]), Line("F_e_N", "|F_e| (wall)", COLORS["F_e"]))
FIGURES: dict[str, tuple[Figure, ...]] = {
    "E1": (
        Figure(
            "E1_fig17-19",
            "Figs. 17-19: force on the operator, one shoulder-yaw axis (E1)",
            _FORCES,
            "tangential force [N]",
            _table6,
        ),
        Figure(
            "E1_following",
            "E1: shoulder-yaw following error (free motion, then the wall)",
            (Line("yaw_error_rad", "yaw error master - slave"),),
            "error [rad]",
            _table6,
        ),
    ),
    "E2": (
        Figure(
            "E2_fig20",
            "Fig. 20: the virtual slave traces a wall, six axes (E2)",
            _MAGNITUDES,
            "force magnitude [N]",
            _words,
        ),
    ),
    "E3": (
        Figure(
            "E3_fig21",
            "Fig. 21: operational force without and with 0.5 kg on the virtual slave's forearm (E3)",
            (
                Line("F_o_without_weight_N", "|F_o| without weight"),
                Line("F_o_with_weight_N", "|F_o| with 0.5 kg"),
            ),
            "operational force [N]",
            _e3_claim,
        ),
    ),
    "E5": (
        Figure(
            "E5_fig23",
            "Fig. 23: the 7-DOF slave traces a wall (E5)",
            _MAGNITUDES,
            "force magnitude [N]",
            _words,
        ),
    ),
}


# -- scales ---------------------------------------------------------------------------------------
def robust_limits(values: list[Array], percentile: float = ROBUST_PERCENTILE) -> tuple[float, float]:
    """Shared y limits: the (100 - p)th and pth percentiles of all finite samples, widened
    by 10 % and to include 0."""
    finite = [v[np.isfinite(v)] for v in values]
    allv = np.concatenate(finite) if finite else np.zeros(0)
    if allv.size == 0:
        return -1.0, 1.0
    lo, hi = float(np.percentile(allv, 100 - percentile)), float(np.percentile(allv, percentile))
    lo, hi = min(lo, 0.0), max(hi, 0.0)
    pad = 0.1 * (hi - lo) or 0.1 * max(abs(hi), 1.0)
    return lo - pad, hi + pad


# -- figures --------------------------------------------------------------------------------------
def _figure(size: tuple[float, float]) -> Any:
    """A matplotlib Figure without pyplot (no global state: safe in server threads)."""
    from matplotlib.figure import Figure as MplFigure

    return MplFigure(figsize=size)


def specs(name: str) -> list[dict[str, Any]]:
    """The figures of an experiment: name, title, panels (per-law figures) or kind."""
    out = [{"name": f.name, "title": f.title, "kind": "per_law"} for f in FIGURES.get(name, ())]
    if name == "E4":
        out += [
            {
                "name": "E4_table7",
                "title": "Table 7: maximum wrist overshoot per axis (E4)",
                "kind": "table7",
            },
            {
                "name": "E4_traces",
                "title": "E4: master and slave wrist positions, free space",
                "kind": "traces",
            },
        ]
    return out


def _plot_per_law(fig_spec: Figure, result: Result) -> tuple[Any, list[str]]:
    by_law = runs(result)
    laws = list(by_law)
    if not laws:
        raise ValueError(f"{result.get('experiment')}: the result has no per-law series to plot")
    arrays: dict[str, dict[str, Array]] = {}
    for law, run in by_law.items():
        names = {ln.key: ln.find(run.signals) for ln in fig_spec.lines}
        arrays[law] = {key: run.signals[name] for key, name in names.items() if name is not None}
    levels = [np.array(_levels(result, law), float) for law in laws] if fig_spec.name == "E3_fig21" else []
    lo, hi = robust_limits([a for d in arrays.values() for a in d.values()])
    if levels:  # the paper's and our reference levels always show
        top = float(np.max(np.concatenate(levels)))
        hi = max(hi, 1.1 * top)
    fig = _figure((9, 2.9 * len(laws)))
    axes = fig.subplots(len(laws), 1, sharex=True, sharey=True, squeeze=False)
    titles: list[str] = []
    for ax, law in zip(axes[:, 0], laws, strict=True):
        t = by_law[law].t
        beyond, peak = 0, 0.0
        for i, ln in enumerate(fig_spec.lines):
            y = arrays[law].get(ln.key)
            if y is None or y.size != t.size:
                continue
            color = ln.color or _PALETTE[i % len(_PALETTE)]
            ax.plot(t, np.clip(y, lo, hi), color=color, lw=1.2, label=ln.label)
            out = np.isfinite(y) & ((y > hi) | (y < lo))
            beyond += int(out.sum())
            if out.any():
                peak = max(peak, float(np.max(np.abs(y[out]))), key=abs)
        if fig_spec.name == "E3_fig21":
            _e3_levels(ax, result, law)
        title = f"({'abcdefgh'[len(titles)]}) {law}"
        titles.append(title)
        ax.set_title(title, loc="left", fontsize=10, fontweight="bold")
        ax.set_title(fig_spec.claim(result, law), loc="right", fontsize=7.5, color="0.25")
        if beyond:
            ax.text(
                0.01,
                0.03,
                f"{beyond} sample{'' if beyond == 1 else 's'} beyond the axis (|peak| {abs(peak):.3g}), clipped",
                transform=ax.transAxes,
                fontsize=7,
                color="0.35",
            )
        ax.set_ylabel(fig_spec.ylabel)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    axes[-1, 0].set_xlabel("sim time t [s]")
    axes[0, 0].set_ylim(lo, hi)
    fig.suptitle(f"{fig_spec.title}\nshared y-scale: 1st-99th percentile of all samples, +10 %", fontsize=10)
    fig.tight_layout()
    return fig, titles


def _levels(result: Result, law: str) -> list[float]:
    """E3's peak levels of a law, the paper's and ours [N] (kept inside the y-scale)."""
    paper = result.get("paper", {}).get(law, {})
    ours = result.get("metrics", {}).get(law, {})
    return [
        float(d[k])
        for d in (paper, ours)
        for k in ("without_weight_N", "with_weight_N")
        if isinstance(d.get(k), (int, float))
    ]


def _e3_levels(ax: Any, result: Result, law: str) -> None:
    paper = result.get("paper", {}).get(law, {})
    ours = result.get("metrics", {}).get(law, {})
    for key, color in (("without_weight_N", _PALETTE[0]), ("with_weight_N", _PALETTE[1])):
        if isinstance(paper.get(key), (int, float)):
            ax.axhline(paper[key], color=color, ls="--", lw=1, alpha=0.8)
        if isinstance(ours.get(key), (int, float)):
            ax.axhline(ours[key], color=color, ls=":", lw=1, alpha=0.8)


def _plot_table7(result: Result) -> tuple[Any, list[str]]:
    ours = result.get("metrics", {}).get("max_overshoot_mm", {})
    paper = result.get("paper", {}).get("max_overshoot_mm", {})
    axes_names = ["x", "y", "z"]
    fig = _figure((6.5, 3.6))
    ax = fig.subplots()
    x = np.arange(3)
    a = [float(ours.get(k, np.nan)) for k in axes_names]
    b = [float(paper.get(k, np.nan)) for k in axes_names]
    ax.bar(x - 0.2, b, 0.4, label="paper (Table 7)", color="0.7")
    ax.bar(x + 0.2, a, 0.4, label="ours", color=_PALETTE[1])
    for i in range(3):
        ax.text(x[i] - 0.2, b[i], f"{b[i]:.1f}", ha="center", va="bottom", fontsize=8)
        ax.text(x[i] + 0.2, a[i], f"{a[i]:.1f}", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x, [f"{k} axis" for k in axes_names])
    ax.set_ylabel("maximum overshoot [mm]")
    ax.set_title("Table 7: maximum wrist overshoot per axis, 7-DOF slave in free space", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig, ["Table 7"]


def _plot_traces(result: Result) -> tuple[Any, list[str]]:
    run = next(iter(runs(result).values()), None)
    if run is None:
        raise ValueError("E4: the result has no series to plot")
    t = run.t

    def trace(name: str) -> Array:
        key = Line(f"{name}_m", name).find(run.signals)
        return run.signals[key] if key is not None else np.full(t.size, np.nan)

    fig = _figure((9, 6.5))
    axes = fig.subplots(3, 1, sharex=True, squeeze=False)
    titles: list[str] = []
    for ax, k, color in zip(axes[:, 0], "xyz", _PALETTE, strict=False):
        ax.plot(t, trace(f"master_{k}"), color=color, lw=1.2, label=f"master {k}")
        ax.plot(t, trace(f"slave_{k}"), color=color, lw=1.2, ls="--", label=f"slave {k}")
        titles.append(f"wrist {k}")
        ax.set_title(titles[-1], loc="left", fontsize=10, fontweight="bold")
        ax.set_ylabel(f"{k} [m]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("sim time t [s]")
    fig.suptitle("E4: master and slave wrist positions (own shoulder frames), free space", fontsize=10)
    fig.tight_layout()
    return fig, titles


def render(result: Result, fig_name: str) -> tuple[Any, list[str]]:
    """A matplotlib figure of `result` and its panel titles (ValueError: unknown figure)."""
    name = str(result.get("experiment"))
    for f in FIGURES.get(name, ()):
        if f.name == fig_name:
            return _plot_per_law(f, result)
    if name == "E4" and fig_name == "E4_table7":
        return _plot_table7(result)
    if name == "E4" and fig_name == "E4_traces":
        return _plot_traces(result)
    valid = ", ".join(sp["name"] for sp in specs(name))
    raise ValueError(f"experiment {name} has no figure {fig_name!r}; valid: {valid}")


def image(result: Result, fig_name: str, fmt: str) -> bytes:
    """One figure as PNG or SVG bytes."""
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r}; valid: {', '.join(FORMATS)}")
    fig, _ = render(result, fig_name)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=110)
    return buf.getvalue()


def write(result: Result, out_dir: str | Path) -> list[dict[str, Any]]:
    """Write every figure of `result` to `out_dir` as PNG and SVG (and its series as CSV);
    returns, per figure, its name, title, panel titles and files."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for spec in specs(str(result.get("experiment"))):
        fig, panels = render(result, spec["name"])
        files = []
        for fmt in FORMATS:
            path = out / f"{spec['name']}.{fmt}"
            fig.savefig(path, format=fmt, dpi=110)
            files.append(str(path))
        path = out / f"{spec['name']}.csv"
        path.write_text(series_csv(result, spec["name"]))
        files.append(str(path))
        written.append({**spec, "panels": panels, "files": files})
    return written


def series_csv(result: Result, fig_name: str) -> str:
    """The series a figure plots, as CSV: t [s] then one column per law and line, with
    units in the header (`impedance/F_o_N (N)`); E4's Table 7 as rows of axis, ours, paper."""
    name = str(result.get("experiment"))
    buf = io.StringIO()
    w = csv.writer(buf)
    if name == "E4" and fig_name == "E4_table7":
        ours = result.get("metrics", {}).get("max_overshoot_mm", {})
        paper = result.get("paper", {}).get("max_overshoot_mm", {})
        w.writerow(["axis", "ours (mm)", "paper (mm)"])
        for k in "xyz":
            w.writerow([k, ours.get(k), paper.get(k)])
        return buf.getvalue()
    by_law = runs(result)
    if name == "E4":
        run = next(iter(by_law.values()), None)
        if run is None:
            raise ValueError("E4: the result has no series")
        keys = list(run.signals)
        w.writerow(["t (s)", *(f"{k} ({run.unit(k)})" for k in keys)])
        for i, t in enumerate(run.t.tolist()):
            w.writerow([t, *(run.signals[k][i] for k in keys)])
        return buf.getvalue()
    spec = next((f for f in FIGURES.get(name, ()) if f.name == fig_name), None)
    if spec is None:
        raise ValueError(f"experiment {name} has no figure {fig_name!r}")
    cols = [(law, key) for law, run in by_law.items() for ln in spec.lines if (key := ln.find(run.signals))]
    w.writerow(["t (s)", *(f"{law}/{key} ({by_law[law].unit(key)})" for law, key in cols)])
    t = next(iter(by_law.values())).t.tolist() if by_law else []
    for i, ti in enumerate(t):
        row = [by_law[law].signals[key][i] if i < by_law[law].signals[key].size else "" for law, key in cols]
        w.writerow([ti, *row])
    return buf.getvalue()
