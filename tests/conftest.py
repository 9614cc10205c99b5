"""Shared fixtures: paths to the real reference data beside the checkout."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("GM_SHARED", ROOT.parent / "shared"))
DATA = SHARED / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not DATA.is_dir():
        pytest.fail(f"shared data not found at {DATA}; set GM_SHARED to the shared/ folder")
    return DATA


@pytest.fixture(scope="session")
def hml3d_ref(shared_data) -> Path:
    return shared_data / "humanml3d-reference"


@pytest.fixture(scope="session")
def bandai_src(shared_data) -> Path:
    return shared_data / "bandai-namco"
