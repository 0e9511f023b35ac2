"""Routes of the experiment figures (`telesar.experiments.figures`): the latest result of
each experiment run in this process, drawn as the paper's figures, and their series as CSV.

GET /api/experiments/{name}/figures lists them (404 until the experiment has run);
GET /api/experiments/{name}/figures/{figure}.png|.svg|.csv serves one.
"""

from __future__ import annotations

from typing import Any

import anyio.to_thread
from fastapi import APIRouter, HTTPException
from fastapi.responses import Response

from telesar.api import schemas
from telesar.api.errors import StrictJSONRoute

router = APIRouter(prefix="/api/experiments", tags=["experiments"], route_class=StrictJSONRoute)

MEDIA = {"png": "image/png", "svg": "image/svg+xml", "csv": "text/csv"}
_404: dict[int | str, dict[str, Any]] = {
    404: {"model": schemas.ErrorBody, "description": "the experiment has not run yet, or no such figure"}
}


def _result(name: str) -> dict[str, Any]:
    from telesar.experiments import figure_data

    result = figure_data.last(name)
    if result is None:
        raise HTTPException(
            404, f"experiment {name!r} has not run in this server yet (POST /api/experiments/{name})"
        )
    return result


@router.get("/{name}/figures", responses=_404, summary="The figures of an experiment's latest result")
async def list_figures(name: str) -> list[dict[str, Any]]:
    """[{name, title, kind, png, svg, csv}]: URLs of each figure and of its series."""
    from telesar.experiments import figures

    _result(name)
    base = f"/api/experiments/{name}/figures"
    return [{**f, **{fmt: f"{base}/{f['name']}.{fmt}" for fmt in MEDIA}} for f in figures.specs(name)]


@router.get(
    "/{name}/figures/{figure}.{fmt}",
    responses={**_404, 200: {"content": {m: {} for m in MEDIA.values()}}},
    summary="One figure (PNG, SVG) or its series (CSV)",
)
async def get_figure(name: str, figure: str, fmt: str) -> Response:
    from telesar.experiments import figures

    if fmt not in MEDIA:
        raise HTTPException(404, f"format {fmt!r}; valid: {', '.join(MEDIA)}")
    result = _result(name)
    if figure not in {f["name"] for f in figures.specs(name)}:
        valid = ", ".join(f["name"] for f in figures.specs(name))
        raise HTTPException(404, f"experiment {name} has no figure {figure!r}; valid: {valid}")

    def draw() -> bytes:
        if fmt == "csv":
            return figures.series_csv(result, figure).encode()
        return figures.image(result, figure, fmt)

    data = await anyio.to_thread.run_sync(draw)
    headers = {"content-disposition": f'attachment; filename="{figure}.csv"'} if fmt == "csv" else {}
    return Response(data, media_type=MEDIA[fmt], headers=headers)
