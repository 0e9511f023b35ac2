"""Readable tables of experiment results: ours beside the paper's."""

from __future__ import annotations

from typing import Any


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if v is None:
        return "-"
    return str(v)


def _rows(metrics: dict[str, Any], paper: dict[str, Any], prefix: str = "") -> list[tuple[str, str, str]]:
    rows: list[tuple[str, str, str]] = []
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        ref = paper.get(key) if isinstance(paper, dict) else None
        if isinstance(value, dict):
            rows.extend(_rows(value, ref if isinstance(ref, dict) else {}, name + "."))
        else:
            rows.append((name, _fmt(value), _fmt(ref)))
    return rows


def format_table(result: dict[str, Any]) -> str:
    """Our metrics beside the paper's numbers (or its qualitative statement)."""
    name = result.get("experiment", "?")
    if name == "E7":  # a map, not a list of metrics (telesar.experiments.stability)
        from telesar.experiments.stability import format_map

        return format_map(result)
    paper = dict(result.get("paper", {}))
    if "table_6" in paper:  # E1: the paper's classification per law
        paper = {law: {k: paper["table_6"][law] for k in ("following",)} for law in paper["table_6"]} | paper
    rows = _rows(result.get("metrics", {}), paper)
    w0 = max([len("metric")] + [len(r[0]) for r in rows])
    w1 = max([len("telesar")] + [len(r[1]) for r in rows])
    lines = [f"{name}", f"{'metric':<{w0}}  {'telesar':>{w1}}  paper", "-" * (w0 + w1 + 9)]
    lines += [f"{a:<{w0}}  {b:>{w1}}  {c}" for a, b, c in rows]
    if "ranking" in result:
        lines.append("")
        ref = result.get("paper", {}).get("ranking", {})
        for k, v in result["ranking"].items():
            lines.append(f"{k}: {v} (paper: {ref.get(k, '-')})")
        t6 = result.get("paper", {}).get("table_6")
        if t6:
            lines.append(
                "paper Table 6: "
                + "; ".join(f"{law}: " + ", ".join(f"{k} {v}" for k, v in d.items()) for law, d in t6.items())
            )
    for key, text in result.get("paper", {}).items():
        if isinstance(text, str):
            lines.append(f"paper {key}: {text}")
    if "protocol" in result:
        lines += ["", "protocol: " + result["protocol"]]
    return "\n".join(lines)
