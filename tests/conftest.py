"""What every test shares: servers write under a temporary data folder and know the
in-process TestClient's host name (tests outside tests/api start servers too)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any

import pytest


@pytest.fixture(scope="session", autouse=True)
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """Every server of the tests writes its recordings under a temporary data folder."""
    path = tmp_path_factory.mktemp("telesar-data")
    old = os.environ.get("TELESAR_DATA_DIR")
    os.environ["TELESAR_DATA_DIR"] = str(path)
    # The in-process TestClient calls itself "testserver": a name the Host check must know.
    os.environ.setdefault("TELESAR_ALLOWED_HOSTS", "testserver")
    yield path
    if old is None:
        os.environ.pop("TELESAR_DATA_DIR", None)
    else:
        os.environ["TELESAR_DATA_DIR"] = old
