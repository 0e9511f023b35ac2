"""`telesar sweep`: a 100-point grid on local processes and on a Dask cluster started here
give the same table; the table and the plots are written."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from telesar import cli
from telesar.errors import ParameterError
from telesar.experiments import sweep

SPEC = {
    "laws": ["symmetric", "impedance"],
    "tools": ["none", "tdpa"],
    "delays_ms": [0, 10, 50, 100, 200],
    "gains": {"K": [19.6, 300, 1000, 3000, 5000]},
    "duration": 0.2,
}


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def test_grid_of_100_is_the_same_locally_and_on_dask(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import pyarrow.parquet as pq
    from distributed import LocalCluster

    assert len(sweep.grid(SPEC)) == 100
    assert cli.main(["sweep", json.dumps(SPEC), "--out", str(tmp_path), "--workers", "2", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["runs"] == 100
    local = pq.read_table(tmp_path / "sweep.parquet").to_pylist()
    for name in ("stability.png", "force_vs_delay.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True) as cluster:
        remote = sweep.run(sweep.grid(SPEC), "dask", cluster.scheduler_address)
    assert len(remote) == len(local) == 100
    for a, b in zip(local, remote, strict=True):
        assert set(a) == set(b) == set(sweep.COLUMNS)
        assert all(_same(a[k], b[k]) for k in sweep.COLUMNS), (a, b)


def test_bad_specs_name_the_field() -> None:
    with pytest.raises(ParameterError, match="walls"):
        sweep.grid({"walls": ["glass"]})
    with pytest.raises(ParameterError, match="duration"):
        sweep.grid({"duration": 0})
    with pytest.raises(ParameterError, match="nope"):
        sweep.load_spec('{"nope": 1}')
    with pytest.raises(ParameterError, match="backend"):
        sweep.run([], "ray")
    # wave variables only for the position-force law
    assert {r.law for r in sweep.grid({"laws": ["symmetric", "force_feedback"], "tools": ["wave"]})} == {
        "force_feedback"
    }
