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


@pytest.fixture(scope="module")
def ref_joints(hml3d_ref):
    """The real HumanML3D sample 012314 as joints (170, 22, 3), metres, 20 fps."""
    import numpy as np

    return np.load(hml3d_ref / "new_joints" / "012314.npy", allow_pickle=False).astype(np.float32)


@pytest.fixture
def scene():
    """A factory-empty bpy scene at 20 fps (tests that use it import bpy with importorskip)."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.fps, sc.render.fps_base = 20, 1.0
    return sc


@pytest.fixture(scope="module")
def joints(ref_joints):
    return ref_joints
