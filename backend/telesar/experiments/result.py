"""What every experiment returns (`ExperimentResult`), so a reader (the CLI table, the
console page) never guesses units or keys.

- `metrics`: per law `{law: {name: value}}` (the laws compared, listed in `laws`), or, for
  an experiment of one law, `{name: value}`; a value is a number or `{axis: number}`.
- `units`: the unit of every metric name ("1": dimensionless).
- `paper`: the paper's values under the same key paths as `metrics` (a number, or the
  paper's own word where it grades instead of measuring), plus `ranking` if it ranks.
- `paper_notes`: what the paper says about a law as a whole, by law.
- `ranking`: which law is best or worst at what (empty if the experiment ranks nothing).
- `series`: per law, the time series of its run(s): `t` [s], the signals and their units.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Series:
    """Time series of one law's run: `t` [s] and signals sampled at those times."""

    t: list[float]
    signals: dict[str, list[float]]
    units: dict[str, str]  # unit of each signal

    def __post_init__(self) -> None:
        missing = set(self.signals) - set(self.units)
        if missing:
            raise ValueError(f"signals without a unit: {sorted(missing)}")
        short = [k for k, v in self.signals.items() if len(v) != len(self.t)]
        if short:
            raise ValueError(f"signals not sampled at t: {short}")

    def as_dict(self) -> dict[str, Any]:
        return {"t": self.t, "units": dict(self.units), "signals": dict(self.signals)}


@dataclass(frozen=True)
class ExperimentResult:
    """One experiment's outcome, ours beside the paper's (see the module docstring)."""

    experiment: str  # E1..E5
    title: str
    source: str  # where the paper reports it ("Fig. 20", "Table 7")
    metrics: dict[str, Any]
    units: dict[str, str]
    protocol: str  # the scripted operator motion and how each metric is computed
    laws: tuple[str, ...] = ()  # the groups of `metrics`, if it is per law
    paper: dict[str, Any] = field(default_factory=dict)
    paper_notes: dict[str, str] = field(default_factory=dict)
    ranking: dict[str, str] = field(default_factory=dict)
    series: dict[str, Series] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.laws and set(self.metrics) != set(self.laws):
            raise ValueError(f"metrics are per law: expected {self.laws}, got {sorted(self.metrics)}")
        groups = [self.metrics[law] for law in self.laws] if self.laws else [self.metrics]
        names = {name for g in groups for name in g}
        missing = names - set(self.units)
        if missing:
            raise ValueError(f"metrics without a unit: {sorted(missing)}")

    def as_dict(self) -> dict[str, Any]:
        """The JSON object of `telesar experiment NAME --json` and POST /api/experiments/NAME."""
        return {
            "experiment": self.experiment,
            "title": self.title,
            "source": self.source,
            "laws": list(self.laws),
            "metrics": self.metrics,
            "units": dict(self.units),
            "paper": self.paper,
            "paper_notes": dict(self.paper_notes),
            "ranking": dict(self.ranking),
            "protocol": self.protocol,
            "series": {law: s.as_dict() for law, s in self.series.items()},
        }
