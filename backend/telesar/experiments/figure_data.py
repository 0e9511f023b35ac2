"""Experiment results as the figures read them: each law's series whatever the result's
shape (`ExperimentResult.as_dict`'s `series[law] = {"t", "units", "signals"}`, or a flat
`{"t", name: [...]}`), the paper's grades and words per law, units from names, and the
latest result of each experiment run in this process (the console's figures)."""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

Array = np.ndarray
Result = dict[str, Any]


#: Units of series by the suffix of their name (F_o_N -> N), longest suffix first.
UNIT_SUFFIXES = (("_mm", "mm"), ("_rad", "rad"), ("_Nm", "N m"), ("_N", "N"), ("_m", "m"), ("_s", "s"))


def unit_of(name: str) -> str:
    """The unit of a series from its name's suffix ("" if it has none); t is [s]."""
    if name in ("t", "time"):
        return "s"
    return next((u for suffix, u in UNIT_SUFFIXES if name.endswith(suffix)), "")


def as_array(v: Any) -> Array:
    return np.array([np.nan if x is None else x for x in v], dtype=float)


@dataclass(frozen=True)
class Run:
    """One law's series, whatever shape the result gives them in."""

    t: Array
    signals: dict[str, Array]
    units: dict[str, str]

    def unit(self, name: str) -> str:
        return self.units.get(name) or unit_of(name)


def runs(result: Result) -> dict[str, Run]:
    """The result's series by law: `series[law] = {"t", "units", "signals": {...}}`
    (ExperimentResult), `series[law] = {"t", name: [...], "units"}`, or one flat
    `series = {"t", name: [...]}` (law "")."""
    series = result.get("series") or {}
    groups = {"": series} if "t" in series else series
    out: dict[str, Run] = {}
    for law, g in groups.items():
        if not isinstance(g, dict) or "t" not in g:
            continue
        given = g.get("signals")
        sig: dict[str, Any] = (
            given
            if isinstance(given, dict)
            else {k: v for k, v in g.items() if k not in ("t", "units", "signals") and isinstance(v, list)}
        )
        out[law] = Run(as_array(g["t"]), {k: as_array(v) for k, v in sig.items()}, dict(g.get("units") or {}))
    return out


def paper_grades(result: Result, law: str) -> dict[str, Any]:
    """The paper's Table 6 grades of a law (either result shape)."""
    paper = result.get("paper", {})
    t6 = paper.get("table_6", {}).get(law)
    if isinstance(t6, dict):
        return t6
    own = paper.get(law)
    return {k: v for k, v in own.items() if isinstance(v, str)} if isinstance(own, dict) else {}


def paper_words(result: Result, law: str) -> str | None:
    said = result.get("paper", {}).get(law)
    if isinstance(said, str):
        return said
    note = result.get("paper_notes", {}).get(law)
    return note if isinstance(note, str) else None


# -- the latest results (the console's figures) --------------------------------------------------
_LAST: dict[str, Result] = {}
_LOCK = threading.Lock()


def remember(result: Result) -> None:
    """Keep `result` as the latest of its experiment."""
    with _LOCK:
        _LAST[str(result.get("experiment"))] = result


def last(name: str) -> Result | None:
    with _LOCK:
        return _LAST.get(name)
