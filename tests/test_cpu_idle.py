"""The PM QoS request that keeps idle cores polling (telesar.sim.cpu_idle)."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from telesar.sim.cpu_idle import IdlePolling


def test_the_request_is_written_as_the_kernel_reads_it_and_held_until_released(tmp_path: Path) -> None:
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    idle = IdlePolling(0, str(device))
    assert idle.acquire() == "poll (cpu_dma_latency 0 us)" and idle.held
    assert idle.acquire() == "poll (cpu_dma_latency 0 us)"  # one request, not two
    assert device.read_bytes() == struct.pack("i", 0)  # a binary int32 [us]
    idle.release()
    assert not idle.held and idle.granted == "default (released)"


def test_a_device_that_cannot_be_opened_changes_nothing_and_says_why(tmp_path: Path) -> None:
    idle = IdlePolling(0, str(tmp_path / "missing" / "cpu_dma_latency"))
    granted = idle.acquire()
    assert granted.startswith("default (not permitted: ") and "cpu_dma_latency" in granted
    assert not idle.held
    idle.release()  # no-op


def test_health_reports_what_idle_cores_do(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """The server asks for it at start-up unless told not to, and says what it got."""
    from telesar.api.app import create_app
    from telesar.config import Settings

    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    monkeypatch.setattr("telesar.sim.cpu_idle.DEVICE", str(device))
    for poll, want in ((True, "poll (cpu_dma_latency 0 us)"), (False, "default (not requested)")):
        settings = Settings(default_session=False, viewer=False, runner_idle_poll=poll, data_dir=tmp_path)
        with TestClient(create_app(settings)) as client:
            assert client.get("/api/health").json()["idle"] == want
