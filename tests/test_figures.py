"""`telesar experiment NAME --plot DIR`: the paper's figures as PNG/SVG/CSV, non-blank,
with the expected panels; the shared y-scale ignores impact spikes; the console routes."""

from __future__ import annotations

import csv
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from telesar import cli
from telesar.experiments import figure_data, figures, registry


@cache
def result(name: str) -> dict[str, Any]:
    return registry.run(name)


def _non_blank(path: Path) -> None:
    img = np.asarray(Image.open(path).convert("L"), float)
    assert img.shape[0] > 200 and img.shape[1] > 400
    dark = float(np.mean(img < 200))  # lines, text, axes
    assert 0.01 < dark < 0.5, dark
    assert img.std() > 10


def test_robust_limits_ignore_a_spike() -> None:
    y = np.sin(np.linspace(0, 20, 5000)) * 3.0
    y[2500:2510] = 150.0  # an impact: 0.2 % of the samples
    lo, hi = figures.robust_limits([y, y * 0.5])
    assert -3.8 < lo < -3.0 and 3.0 < hi < 3.8


def test_cli_plot_writes_the_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["experiment", "E3", "--plot", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "Fig. 21" in err
    for ext in ("png", "svg", "csv"):
        assert (tmp_path / f"E3_fig21.{ext}").stat().st_size > 1000
    _non_blank(tmp_path / "E3_fig21.png")
    assert (tmp_path / "E3_fig21.svg").read_text().lstrip().startswith("<?xml")
    rows = list(csv.reader((tmp_path / "E3_fig21.csv").open()))
    assert rows[0][0] == "t (s)" and len(rows[0]) == 5
    for col, (law, weight) in zip(
        rows[0][1:], [(a, b) for a in ("symmetric", "impedance") for b in ("without", "with")], strict=True
    ):
        assert col.startswith(f"{law}/F_o_{weight}_weight") and col.endswith(" (N)"), col
    assert len(rows) > 200 and float(rows[-1][0]) > 8.5


def test_e3_and_e4_figures_have_the_expected_panels(tmp_path: Path) -> None:
    written = figures.write(result("E3"), tmp_path)
    assert [f["name"] for f in written] == ["E3_fig21"]
    assert written[0]["panels"] == ["(a) symmetric", "(b) impedance"]
    written = {f["name"]: f for f in figures.write(result("E4"), tmp_path)}
    assert set(written) == {"E4_table7", "E4_traces"}
    assert written["E4_traces"]["panels"] == ["wrist x", "wrist y", "wrist z"]
    for name in written:
        _non_blank(tmp_path / f"{name}.png")
    rows = list(csv.reader((tmp_path / "E4_table7.csv").open()))
    assert rows[0] == ["axis", "ours (mm)", "paper (mm)"] and rows[1][2] == "11.6"


def test_every_series_carries_t_and_units() -> None:
    for name in ("E3", "E4"):
        for g in result(name)["series"].values():
            assert len(g["t"]) > 100 and set(g["units"]) == set(g["signals"])


def test_console_routes_serve_the_latest_figures() -> None:
    from fastapi.testclient import TestClient

    from telesar.api.app import create_app
    from telesar.config import Settings

    figure_data.remember(result("E3"))
    with TestClient(create_app(Settings(viewer=False, default_session=False))) as c:
        listing = c.get("/api/experiments/E3/figures").json()
        assert [f["name"] for f in listing] == ["E3_fig21"]
        r = c.get(listing[0]["svg"])
        assert r.status_code == 200 and r.headers["content-type"].startswith("image/svg+xml")
        r = c.get(listing[0]["png"])
        assert r.status_code == 200 and r.content[:4] == b"\x89PNG"
        r = c.get(listing[0]["csv"])
        assert r.status_code == 200 and r.text.startswith("t (s),")
        assert c.get("/api/experiments/E3/figures/nope.png").status_code == 404
        with figure_data._LOCK:
            figure_data._LAST.pop("E2", None)
        r = c.get("/api/experiments/E2/figures")
        assert r.status_code == 404 and "has not run" in r.text


def _flat_shape(result: dict[str, Any]) -> dict[str, Any]:
    """The same result in the older flat shape: series[law] = {t, name_unit: [...],
    units}, Table 6 grades under paper.table_6 (figures read both)."""
    out = dict(result)
    out["series"] = {
        law: {
            "t": g["t"],
            **{f"{k}_{g['units'][k]}": v for k, v in g["signals"].items()},
            "units": {"t": "s", **{f"{k}_{u}": u for k, u in g["units"].items()}},
        }
        for law, g in result["series"].items()
    }
    return out


def test_figures_read_the_flat_shape_too(tmp_path: Path) -> None:
    for name, panels in (("E3", ["(a) symmetric", "(b) impedance"]), ("E4", ["Table 7"])):
        written = figures.write(_flat_shape(result(name)), tmp_path)
        assert written[0]["panels"] == panels
        for f in written:
            _non_blank(tmp_path / f"{f['name']}.png")
    rows = list(csv.reader((tmp_path / "E3_fig21.csv").open()))
    assert rows[0][1] == "symmetric/F_o_without_weight_N (N)" and len(rows) > 200
    rows = list(csv.reader((tmp_path / "E4_traces.csv").open()))
    assert "slave_x_m (m)" in rows[0] and len(rows) > 200
