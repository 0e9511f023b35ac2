"""Counting the compiled engine's C calls (`ts_run`) in a test."""

from __future__ import annotations

import pytest

from telesar import engine


def count_c_calls(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """From now until the test ends, each `ts_run` call appends its session count here."""
    lib = engine.load()
    calls: list[int] = []
    real = lib.ts_run

    def counted(ptrs: object, count: int) -> None:
        calls.append(count)
        real(ptrs, count)

    monkeypatch.setattr(lib, "ts_run", counted)
    return calls
