"""Fixtures the test modules share."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def key_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh mission key in a file (0600), for a module's keyed launches (the attack tests')."""
    path = tmp_path_factory.mktemp("key") / "mission.key"
    path.write_bytes(os.urandom(32))
    path.chmod(0o600)
    return path
