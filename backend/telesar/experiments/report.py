"""Readable tables of experiment results (`ExperimentResult.as_dict()`): ours beside the
paper's."""

from __future__ import annotations

from typing import Any


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if v is None:
        return "-"
    return str(v)


def _rows(
    metrics: dict[str, Any], paper: dict[str, Any], units: dict[str, str], prefix: str = ""
) -> list[tuple[str, str, str, str]]:
    """(key path, unit, ours, paper) per metric leaf; a unit is that of the metric's name
    (the first key below a law, or a top-level key)."""
    rows: list[tuple[str, str, str, str]] = []
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        ref = paper.get(key) if isinstance(paper, dict) else None
        if isinstance(value, dict):
            rows.extend(_rows(value, ref if isinstance(ref, dict) else {}, units, name + "."))
        else:
            unit = next((units[p] for p in name.split(".") if p in units), "")
            rows.append((name, unit, _fmt(value), _fmt(ref)))
    return rows


def format_table(result: dict[str, Any]) -> str:
    """Our metrics beside the paper's numbers (or its grades), then the ranking, the paper's
    notes and the protocol."""
    name = result.get("experiment", "?")
    if name == "E7":  # a map, not a list of metrics (telesar.experiments.stability)
        from telesar.experiments.stability import format_map

        return format_map(result)
    title = f"{name}: {result['title']}" if result.get("title") else str(name)
    if result.get("source"):
        title += f" (paper: {result['source']})"
    paper = dict(result.get("paper", {}))
    rows = _rows(result.get("metrics", {}), paper, dict(result.get("units", {})))
    w0 = max([len("metric")] + [len(r[0]) for r in rows])
    w1 = max([len("unit")] + [len(r[1]) for r in rows])
    w2 = max([len("telesar")] + [len(r[2]) for r in rows])
    lines = [title, f"{'metric':<{w0}}  {'unit':<{w1}}  {'telesar':>{w2}}  paper", "-" * (w0 + w1 + w2 + 11)]
    lines += [f"{a:<{w0}}  {u:<{w1}}  {b:>{w2}}  {c}" for a, u, b, c in rows]
    ranking = result.get("ranking") or {}
    if ranking:
        lines.append("")
        ref = paper.get("ranking", {})
        lines += [f"{k}: {v} (paper: {ref.get(k, '-')})" for k, v in ranking.items()]
    for law, text in (result.get("paper_notes") or {}).items():
        lines.append(f"paper on {law}: {text}")
    if result.get("protocol"):
        lines += ["", "protocol: " + result["protocol"]]
    return "\n".join(lines)
