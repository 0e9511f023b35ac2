"""Telemetry as CSV and Parquet files: they round-trip to the JSON window exactly; the
buffer length is configurable per session within the server's limit."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterator

import numpy as np
import pyarrow.parquet as pq
import pytest
from fastapi.testclient import TestClient

from telesar.api.app import create_app
from telesar.config import Settings


@pytest.fixture(scope="module")
def client() -> Iterator[TestClient]:
    app = create_app(Settings(viewer=False, default_session=False, max_telemetry_seconds=30))
    with TestClient(app) as c:
        yield c


def _session(client: TestClient, **body: object) -> str:
    r = client.post("/api/sessions", json={"clock": "manual", "scenario": "telesar", **body})
    assert r.status_code == 201, r.text
    sid = str(r.json()["id"])
    r = client.put(f"/api/sessions/{sid}/operator", json={"position": [0.3, -0.1, -0.2]})
    assert r.status_code == 200, r.text
    assert client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.3}).status_code == 200
    return sid


def _json_columns(body: dict) -> dict[str, list[float]]:
    """The JSON window as flat columns named as the files name them."""
    out: dict[str, list[float]] = {}
    for name, rows in body["data"].items():
        width = body["fields"][name]
        for i in range(width):
            col = name if width == 1 else f"{name}[{i}]"
            out[col] = [
                np.nan if (r if width == 1 else r[i]) is None else (r if width == 1 else r[i]) for r in rows
            ]
    return out


def test_csv_and_parquet_round_trip(client: TestClient) -> None:
    sid = _session(client)
    params = {"seconds": 0.25, "hz": 200}
    body = client.get(f"/api/sessions/{sid}/telemetry", params=params).json()
    expected = _json_columns(body)

    r = client.get(f"/api/sessions/{sid}/telemetry", params={**params, "format": "csv"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    assert "attachment" in r.headers["content-disposition"]
    rows = list(csv.reader(io.StringIO(r.text)))
    header, table = rows[0], np.array(rows[1:], dtype=float)
    assert (
        header[0] == "t (s)"
        and "F_e[0] (N)" in header
        and "F_e[3] (N m)" in header
        and "q_s[6] (rad)" in header
    )
    assert table.shape == (body["rows"], len(expected)) == (50, len(header))
    for j, col in enumerate(header):
        name = col.rsplit(" (", 1)[0]
        np.testing.assert_array_equal(table[:, j], np.array(expected[name], float), err_msg=name)

    r = client.get(f"/api/sessions/{sid}/telemetry", params={**params, "format": "parquet"})
    assert r.status_code == 200 and r.headers["content-type"] == "application/vnd.apache.parquet"
    t = pq.read_table(io.BytesIO(r.content))
    assert t.num_rows == 50 and t.column_names == list(expected)
    assert t.schema.field("tau_s[0]").metadata == {b"unit": b"N m"}
    assert json.loads(t.schema.metadata[b"telesar.units"])["x_s[4]"] == "rad"
    for name, values in expected.items():
        np.testing.assert_array_equal(t.column(name).to_numpy(), np.array(values, float), err_msg=name)

    r = client.get(f"/api/sessions/{sid}/telemetry", params={"fields": "t,F_o", "format": "csv"})
    assert r.text.splitlines()[0].split(",")[:2] == ["t (s)", "F_o[0] (N)"]
    r = client.get(f"/api/sessions/{sid}/telemetry", params={"format": "xlsx"})
    assert r.status_code == 422 and "format" in r.text


def test_buffer_length_is_configurable_within_the_limit(client: TestClient) -> None:
    sid = _session(client, telemetry_seconds=20)
    assert client.get(f"/api/sessions/{sid}/telemetry", params={"seconds": 15}).status_code == 200
    r = client.get(f"/api/sessions/{sid}/telemetry", params={"seconds": 25})
    assert r.status_code == 422 and "20 s" in r.text
    r = client.post("/api/sessions", json={"clock": "manual", "telemetry_seconds": 60})
    assert r.status_code == 422 and "telemetry_seconds" in r.text and "30" in r.text


def test_recording_limit_is_reported(tmp_path: object) -> None:
    from pathlib import Path

    app = create_app(
        Settings(viewer=False, default_session=False, data_dir=Path(str(tmp_path)), max_recording_seconds=0.2)
    )
    with TestClient(app) as c:
        sid = _session(c)
        r = c.post(f"/api/sessions/{sid}/recording", json={"action": "start"})
        assert r.status_code == 200, r.text
        rec_id = r.json()["id"]
        assert r.json()["law"] == "impedance" and r.json()["scenario"] == "telesar"
        c.post(f"/api/sessions/{sid}/step", json={"seconds": 0.5})
        (info,) = [m for m in c.get("/api/recordings").json() if m["id"] == rec_id]
        assert info["state"] == "complete" and "length limit of 0.2 s" in info["note"]
        assert info["seconds"] == pytest.approx(0.2) and info["bytes"] > 0
        assert c.get(f"/api/sessions/{sid}/state").json()["recording"] is None
        # A new recording may start at once.
        assert c.post(f"/api/sessions/{sid}/recording", json={"action": "start"}).status_code == 200
        assert c.post(f"/api/sessions/{sid}/recording", json={"action": "stop"}).status_code == 200


def test_empty_windows_are_tables_without_rows(client: TestClient) -> None:
    sid = client.post("/api/sessions", json={"clock": "manual"}).json()["id"]  # no tick yet
    for fmt in ("csv", "parquet"):
        r = client.get(f"/api/sessions/{sid}/telemetry", params={"format": fmt})
        assert r.status_code == 200, r.text
    assert client.get(f"/api/sessions/{sid}/telemetry", params={"format": "csv"}).text.startswith("t (s),")
    r = client.get(f"/api/sessions/{sid}/telemetry", params={"format": "parquet"})
    assert pq.read_table(io.BytesIO(r.content)).num_rows == 0


def test_tiny_buffers_are_refused(client: TestClient) -> None:
    r = client.post("/api/sessions", json={"clock": "manual", "telemetry_seconds": 1e-5})
    assert r.status_code == 422 and "telemetry_seconds" in r.text
