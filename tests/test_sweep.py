"""`telesar sweep`: a 100-point grid on local processes, on a Dask cluster and on a Ray
cluster started here gives the same table; the table and the plots are written; a sweep's
own Ray cluster leaves no process behind; a missing backend or an unreachable address is a
clear error."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import math
import os
import socket
import sys
from pathlib import Path
from typing import Any

import pytest
from ray_head import LOOPBACK, ray_head, ray_processes, wait_gone

import telesar
from telesar import cli
from telesar.errors import BackendError, ParameterError
from telesar.experiments import parallel, sweep

# Ray reads this when it is imported: its servers (and its clients' idea of this node) on the
# loopback interface only, like the clusters the tests start.
os.environ.update(LOOPBACK)

SPEC = {
    "laws": ["symmetric", "impedance"],
    "tools": ["none", "tdpa"],
    "delays_ms": [0, 10, 50, 100, 200],
    "gains": {"K": [19.6, 300, 1000, 3000, 5000]},
    "duration": 0.2,
}
KEY = ("law", "tool", "delay_ms", "wall", "M", "B", "K")


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def _assert_same_table(local: list[dict[str, Any]], remote: list[dict[str, Any]]) -> None:
    assert len(remote) == len(local)
    for a, b in zip(local, remote, strict=True):
        assert set(a) == set(b) == set(sweep.COLUMNS)
        assert all(_same(a[k], b[k]) for k in sweep.COLUMNS), (a, b)


def _key(row: dict[str, Any]) -> tuple[Any, ...]:
    return tuple("nan" if isinstance(row[k], float) and math.isnan(row[k]) else row[k] for k in KEY)


@pytest.fixture(scope="module")
def local(tmp_path_factory: pytest.TempPathFactory) -> list[dict[str, Any]]:
    """The grid through the CLI on 2 local processes: its table (and plots written)."""
    import pyarrow.parquet as pq

    out = tmp_path_factory.mktemp("sweep")
    assert len(sweep.grid(SPEC)) == 100
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        code = cli.main(["sweep", json.dumps(SPEC), "--out", str(out), "--workers", "2", "--json"])
    assert code == 0
    assert json.loads(stdout.getvalue())["runs"] == 100
    for name in ("stability.png", "force_vs_delay.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows: list[dict[str, Any]] = pq.read_table(out / "sweep.parquet").to_pylist()
    assert len(rows) == 100
    return rows


def test_grid_of_100_is_the_same_on_dask(local: list[dict[str, Any]]) -> None:
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0"
    ) as cluster:
        remote = sweep.run(sweep.grid(SPEC), "dask", cluster.scheduler_address)
    _assert_same_table(local, remote)


def test_grid_of_100_is_the_same_on_a_ray_cluster(local: list[dict[str, Any]]) -> None:
    """The cluster's workers have neither our PYTHONPATH nor our working directory: they run
    the telesar the sweep ships (the driver's), with its models."""
    during: dict[int, str] = {}

    def progress(done: int, total: int) -> None:
        if done == 1:
            during.update(ray_processes(head.pid))

    with ray_head(num_cpus=2) as head:
        remote = sweep.run(sweep.grid(SPEC), "ray", head.address, progress=progress)
        [(_, spec)] = list(parallel.completed(importlib.util.find_spec, ["telesar"], "ray", head.address))
    _assert_same_table(local, remote)
    assert spec is not None and spec.origin is not None
    shipped = Path(spec.origin).parent
    assert shipped != Path(telesar.__file__).parent and (shipped / "models" / "README.md").is_file()
    assert any("raylet" in cmd for cmd in during.values()), during  # the snapshot saw the cluster
    assert not wait_gone(during | head.processes)


def test_a_sweeps_own_ray_cluster_gives_the_same_rows_and_stops(local: list[dict[str, Any]]) -> None:
    """No address: the sweep starts a 2-CPU Ray cluster on this machine and shuts it down."""
    small = SPEC | {"delays_ms": [0, 100], "gains": {"K": [300]}}
    during: dict[int, str] = {}

    def progress(done: int, total: int) -> None:
        if done == 1:
            during.update(ray_processes(os.getpid()))

    rows = sweep.run(sweep.grid(small), "ray", workers=2, progress=progress)
    by_key = {_key(r): r for r in local}
    _assert_same_table([by_key[_key(r)] for r in rows], rows)
    assert len(rows) == 8
    assert any("raylet" in cmd for cmd in during.values()), during
    assert not wait_gone(during)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_unreachable_cluster_and_missing_backend_are_clear_errors(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    runs = sweep.grid(SPEC)[:1]
    port = _free_port()
    for backend, address in (
        ("ray", f"127.0.0.1:{port}"),
        ("ray", f"ray://127.0.0.1:{port}"),
        ("dask", f"tcp://127.0.0.1:{port}"),
    ):
        with pytest.raises(BackendError, match=f"cannot connect to the .* at {address}"):
            sweep.run(runs, backend, address)
    argv = ["sweep", json.dumps(SPEC), "--backend", "ray", "--address", f"127.0.0.1:{port}"]
    assert cli.main(argv) == 2
    assert f"127.0.0.1:{port}" in capsys.readouterr().err
    for backend, module in (("ray", "ray"), ("dask", "distributed")):
        with monkeypatch.context() as m:
            m.setitem(sys.modules, module, None)  # import fails as if not installed
            with pytest.raises(BackendError, match=r"pip install 'telesar\[sweep\]'"):
                sweep.run(runs, backend)
    with pytest.raises(ParameterError, match="address"):
        sweep.run(runs, "local", "127.0.0.1:1")


def test_bad_specs_name_the_field() -> None:
    with pytest.raises(ParameterError, match="walls"):
        sweep.grid({"walls": ["glass"]})
    with pytest.raises(ParameterError, match="duration"):
        sweep.grid({"duration": 0})
    with pytest.raises(ParameterError, match="nope"):
        sweep.load_spec('{"nope": 1}')
    with pytest.raises(ParameterError, match="backend"):
        sweep.run([], "spark")
    # wave variables only for the position-force law
    assert {r.law for r in sweep.grid({"laws": ["symmetric", "force_feedback"], "tools": ["wave"]})} == {
        "force_feedback"
    }
