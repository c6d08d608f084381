"""Shared fixtures: the reference data folder and small capture factories."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from gaafdex_core.capture import CameraIntrinsics, RGBDCapture

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def shared() -> Path:
    """``$GAAFDEX_SHARED`` (the reference data); tests that need it skip without it."""
    value = os.environ.get("GAAFDEX_SHARED")
    if not value:
        pytest.skip("GAAFDEX_SHARED is not set: no reference data")
    path = Path(value)
    if not (path / "reference").is_dir():
        pytest.skip(f"GAAFDEX_SHARED={value} has no reference/ folder")
    return path


def make_capture(width: int = 64, height: int = 48, *, depth: float | np.ndarray = 0.5,
                 seed: int = 0, T_world_camera: np.ndarray | None = None,
                 tool: str | None = None, tasks: tuple[str, ...] = ()) -> RGBDCapture:
    """A small capture with random colours and the given depth (a plane by default)."""
    rng = np.random.default_rng(seed)
    color = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    depth_m = np.broadcast_to(np.asarray(depth, np.float32), (height, width)).copy()
    intr = CameraIntrinsics(width, height, 60.0, 61.0, width / 2 - 0.5, height / 2 - 0.5)
    return RGBDCapture(color, depth_m, intr, np.eye(4) if T_world_camera is None
                       else T_world_camera, tool=tool, tasks=tasks, capture_id="factory")


@pytest.fixture
def capture_factory():
    """The :func:`make_capture` factory."""
    return make_capture
