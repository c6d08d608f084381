"""The RGB-D capture value: one colour + depth frame with its pinhole camera and pose.

Conventions (DESIGN.md §3–4): colour is H×W×3 uint8 RGB; depth in memory is float32 metres with
NaN where invalid; the camera frame is OpenCV's (x right, y down, z forward);
``T_world_camera`` maps camera-frame points into the world frame.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gaafdex_core.errors import InputError
from gaafdex_core.taxonomy import check_task, check_tool

#: What a capture id may be: it names record, heatmap and export files, so only letters,
#: digits, ``.``, ``_`` and ``-``, starting with a letter or digit, at most 128 characters.
CAPTURE_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}")
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_I3 = np.eye(3)


def check_capture_id(capture_id: object, *, source: str | None = None) -> str:
    """``capture_id`` if it is a safe file-name part (:data:`CAPTURE_ID`), else an
    :class:`InputError`."""
    if not isinstance(capture_id, str) or not CAPTURE_ID.fullmatch(capture_id):
        raise InputError(source, "capture_id", "letters, digits, '.', '_' or '-' (at most 128, "
                         "starting with a letter or digit)", capture_id)
    return capture_id


def safe_capture_id(name: str) -> str:
    """A capture id made from any name (a file stem, a folder name): other characters
    become ``_``."""
    out = re.sub(r"[^A-Za-z0-9._-]", "_", name).lstrip("._-")[:128]
    return out or "capture"


def check_pose(T: Any, *, source: str | None = None, field_name: str = "T_world_camera"
               ) -> np.ndarray:
    """``T`` as a 4×4 float rigid transform, else an :class:`InputError`."""
    T = np.asarray(T, dtype=np.float64)
    if (T.shape != (4, 4) or not np.isfinite(T).all()
            or np.abs(T[3] - _LAST_ROW).max() > 1e-8):
        raise InputError(source, field_name, "a finite 4×4 rigid transform",
                         T.tolist() if T.size <= 16 else f"shape {T.shape}")
    R = T[:3, :3]
    if np.abs(R @ R.T - _I3).max() > 1e-4 or np.linalg.det(R) < 0:
        raise InputError(source, field_name, "a rotation in its upper-left 3×3", R.tolist())
    return T


@dataclass(frozen=True)
class CameraIntrinsics:
    """A pinhole camera: image size in pixels, focal lengths and principal point in pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or value <= 0:
                raise InputError(None, name, "a positive integer", value)
        for name in ("fx", "fy"):
            value = getattr(self, name)
            if not math.isfinite(value) or not 1.0 <= value <= 1e6:
                raise InputError(None, name, "a focal length of 1 … 1,000,000 pixels", value)
        for name in ("cx", "cy"):
            if not math.isfinite(getattr(self, name)):
                raise InputError(None, name, "a finite number", getattr(self, name))

    @property
    def K(self) -> np.ndarray:
        """The 3×3 camera matrix."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    @classmethod
    def from_K(cls, K: np.ndarray, width: int, height: int, *, source: str | None = None,
               field_name: str = "K") -> CameraIntrinsics:
        """Intrinsics from a 3×3 camera matrix (rejects a skewed or non-finite one)."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise InputError(source, field_name, "a finite 3×3 camera matrix", K.tolist())
        if abs(K[0, 1]) > 1e-9 or abs(K[2, 2] - 1.0) > 1e-9:
            raise InputError(source, field_name, "a pinhole matrix [[fx,0,cx],[0,fy,cy],[0,0,1]]",
                             K.tolist())
        try:
            return cls(int(width), int(height), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]),
                       float(K[1, 2]))
        except InputError as err:
            raise InputError(source, f"{field_name}.{err.field}", err.expected, err.got) from None


@dataclass
class RGBDCapture:
    """One RGB-D frame with its camera.

    ``color`` H×W×3 uint8 RGB; ``depth_m`` H×W float32 metres, NaN where invalid;
    ``T_world_camera`` 4×4 (identity when the hand-eye calibration is unknown).
    """

    color: np.ndarray
    depth_m: np.ndarray
    intrinsics: CameraIntrinsics
    T_world_camera: np.ndarray = field(default_factory=lambda: np.eye(4))
    tool: str | None = None
    tasks: tuple[str, ...] = ()
    capture_id: str = "capture"
    source: str | None = None  # the file errors about the capture name (its camera.json)
    depth_source: str | None = None  # the file the depth came from, when not ``source``
    #: where the frame was recorded, for a frame taken from a recording: {"bag", "stamp_ns",
    #: "time_s", "color_topic", "depth_topic", …} (camera.json's ``origin``)
    origin: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        src = self.source
        if self.color.ndim != 3 or self.color.shape[2] != 3 or self.color.dtype != np.uint8:
            raise InputError(src, "color", "an H×W×3 uint8 RGB image",
                             f"{self.color.dtype} array of shape {self.color.shape}")
        if self.depth_m.ndim != 2:
            raise InputError(src, "depth", "an H×W depth map", f"shape {self.depth_m.shape}")
        if self.depth_m.shape != self.color.shape[:2]:
            raise InputError(src, "depth", f"the colour image's size {self.color.shape[1]}×"
                             f"{self.color.shape[0]} (W×H)",
                             f"{self.depth_m.shape[1]}×{self.depth_m.shape[0]}")
        intr = self.intrinsics
        if (intr.height, intr.width) != self.color.shape[:2]:
            raise InputError(src, "width/height", f"the image's size {self.color.shape[1]}×"
                             f"{self.color.shape[0]}", f"{intr.width}×{intr.height}")
        depth = np.asarray(self.depth_m, dtype=np.float32)
        depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.float32(np.nan))
        self.depth_m = depth.astype(np.float32, copy=False)
        self.T_world_camera = check_pose(self.T_world_camera, source=src)
        if self.tool is not None:
            check_tool(self.tool, source=src)
        self.tasks = tuple(check_task(t, source=src, field="tasks") for t in self.tasks)
        check_capture_id(self.capture_id, source=src)

    @property
    def height(self) -> int:
        """Image height in pixels."""
        return int(self.color.shape[0])

    @property
    def width(self) -> int:
        """Image width in pixels."""
        return int(self.color.shape[1])

    @property
    def valid_depth(self) -> np.ndarray:
        """H×W bool: where depth is valid."""
        return np.isfinite(self.depth_m)


def capture_info(capture: RGBDCapture) -> dict[str, Any]:
    """A summary for people and scripts: size, intrinsics, valid-depth fraction, depth range."""
    valid = capture.depth_m[capture.valid_depth]
    intr = capture.intrinsics
    return {
        "capture_id": capture.capture_id,
        "source": capture.source,
        "width": intr.width,
        "height": intr.height,
        "fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy,
        "valid_depth_fraction": float(valid.size / capture.depth_m.size),
        "depth_min_m": float(valid.min()) if valid.size else None,
        "depth_median_m": float(np.median(valid)) if valid.size else None,
        "depth_max_m": float(valid.max()) if valid.size else None,
        "T_world_camera": capture.T_world_camera.tolist(),
        "tool": capture.tool,
        "tasks": list(capture.tasks),
        "origin": capture.origin,
    }

