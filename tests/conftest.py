from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")

REPO = Path(__file__).resolve().parents[1]
SHARED_CAD = REPO.parent / "shared" / "cad"


@pytest.fixture(scope="session")
def shared_cad() -> Path:
    assert SHARED_CAD.is_dir(), f"../shared/cad is missing (looked in {SHARED_CAD})"
    return SHARED_CAD
