"""Schema fuzzing (schemathesis) against the real server: every operation of the OpenAPI
schema (sessions, the control lock, recordings, laws, health, the viewer page), whatever
the schema allows or not: no 5xx, no stack trace, and every documented response conforms
to its schema and content type. Path ids point at a real manual session so bodies are
validated against it; sessions the fuzzer creates are deleted again, and a control lock it
takes is released after each case so the other writes keep being exercised. Left out:
stepping, the experiments (they legitimately take seconds to minutes) and deleting
sessions (the fuzz session must stay). Bounded: 12 examples per operation, 10 s per case."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import content_type_conformance, not_a_server_error, response_schema_conformance

from telesar.api.app import create_app
from telesar.config import Settings

_full = schemathesis.openapi.from_dict(create_app(Settings(viewer=False, default_session=False)).openapi())
schema = _full.exclude(path_regex=r"/(step|experiments/\{name\})$").exclude(
    method="DELETE", path="/api/sessions/{session_id}"
)
CHECKS = [not_a_server_error, response_schema_conformance, content_type_conformance]
#: Operations the fuzzer must reach (the new routes among them).
REQUIRED = {
    ("POST", "/api/sessions/{session_id}/lock"),
    ("DELETE", "/api/sessions/{session_id}/lock"),
    ("GET", "/api/sessions/{session_id}/lock"),
    ("POST", "/api/sessions/{session_id}/recording"),
    ("GET", "/api/recordings"),
    ("GET", "/api/recordings/{recording_id}"),
    ("DELETE", "/api/recordings/{recording_id}"),
    ("POST", "/api/sessions/{session_id}/estop"),
    ("PUT", "/api/sessions/{session_id}/operator"),
    ("PUT", "/api/sessions/{session_id}/head"),
    ("GET", "/api/sessions/{session_id}/eyes"),
}


def test_schema_covers_the_new_routes() -> None:
    ops = {(op.method.upper(), op.path) for op in (r.ok() for r in schema.get_all_operations())}  # type: ignore[union-attr]
    assert ops >= REQUIRED, REQUIRED - ops


@pytest.fixture(scope="module")
def fuzz_server(start_server: Callable[[Any], Any]) -> str:
    """A server without viewers (the fuzzer creates and deletes many sessions) and without
    the write rate limit (tested on its own; here it would only turn cases into 429s)."""
    return str(start_server(create_app(Settings(viewer=False, default_session=False, rate_limit=0))).url)


@pytest.fixture(scope="module")
def fuzz_session(fuzz_server: str) -> str:
    r = httpx.post(f"{fuzz_server}/api/sessions", json={"clock": "manual"}, timeout=30)
    assert r.status_code == 201
    return str(r.json()["id"])


def _free_the_lock(base: str, sid: str) -> None:
    lock = httpx.get(f"{base}/api/sessions/{sid}/lock", timeout=30).json()
    if lock.get("holder") is not None:
        grant = httpx.post(
            f"{base}/api/sessions/{sid}/lock", json={"client": "fuzz-cleanup", "takeover": True}, timeout=30
        ).json()
        httpx.delete(
            f"{base}/api/sessions/{sid}/lock", headers={"X-Telesar-Lease": grant["lease"]}, timeout=30
        )


@pytest.mark.timeout(120)
@schema.parametrize()
@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck), database=None)
def test_no_server_errors(case: schemathesis.Case, fuzz_server: str, fuzz_session: str) -> None:
    if case.path_parameters and "session_id" in case.path_parameters:
        case.path_parameters["session_id"] = fuzz_session
    start = time.monotonic()
    response = case.call(base_url=fuzz_server, timeout=30)
    assert time.monotonic() - start < 10, (case.method, case.formatted_path)
    try:
        viewer_off = response.status_code == 503 and case.formatted_path.startswith("/viewer/")
        assert response.status_code < 500 or viewer_off, (
            case.method,
            case.formatted_path,
            case.body,
            response.text,
        )
        # Binary bodies (the eye images) are not text: decode leniently.
        assert "Traceback" not in response.content.decode("utf-8", "replace")
        if not viewer_off:
            case.validate_response(response, checks=CHECKS)
    finally:
        if case.method == "POST" and case.formatted_path == "/api/sessions" and response.status_code == 201:
            httpx.delete(f"{fuzz_server}/api/sessions/{response.json()['id']}", timeout=30)
        if case.formatted_path.endswith("/lock"):
            _free_the_lock(fuzz_server, fuzz_session)
