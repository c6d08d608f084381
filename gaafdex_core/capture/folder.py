"""The project's capture folder (DESIGN.md §4): ``color.png|jpg``, ``depth.png``, ``camera.json``.

:func:`read_capture_meta` reads ``camera.json`` alone (what a scan of thousands of folders
needs); :func:`load_capture_folder` also decodes the images.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.capture.fields import integer_field, matrix_field, number_field
from gaafdex_core.capture.rgbd import CameraIntrinsics, RGBDCapture, check_capture_id, check_pose
from gaafdex_core.errors import InputError
from gaafdex_core.io import read_color, read_depth_png, read_json, write_image, write_json
from gaafdex_core.taxonomy import check_task, check_tool

CAMERA_JSON = "camera.json"
DEPTH_PNG = "depth.png"
COLOR_NAMES = ("color.png", "color.jpg", "color.jpeg")
DEFAULT_DEPTH_SCALE = 1000.0


def find_color(folder: Path) -> Path:
    """The colour image of a capture folder (``color.png`` or ``color.jpg``)."""
    for name in COLOR_NAMES:
        if (folder / name).exists():
            return folder / name
    raise InputError(folder, "color", "color.png or color.jpg in the capture folder",
                     "neither file")


def is_capture_folder(path: Path) -> bool:
    """Whether ``path`` is a folder holding a ``camera.json``."""
    return os.path.isfile(os.path.join(path, CAMERA_JSON))


@dataclass(frozen=True)
class CaptureMeta:
    """What a capture folder's ``camera.json`` says (validated), without the images."""

    folder: Path
    intrinsics: CameraIntrinsics
    depth_scale: float
    T_world_camera: np.ndarray
    tool: str | None
    tasks: tuple[str, ...]
    capture_id: str
    origin: dict[str, Any] | None = None

    @property
    def camera_path(self) -> Path:
        """The ``camera.json`` file."""
        return self.folder / CAMERA_JSON


def read_capture_meta(folder: str | Path) -> CaptureMeta:
    """Read and validate a capture folder's ``camera.json`` (the images are not opened)."""
    folder = Path(folder)
    camera_path = folder / CAMERA_JSON
    src = str(camera_path)
    meta = read_json(camera_path, field_name=CAMERA_JSON)
    if not isinstance(meta, dict):
        raise InputError(camera_path, None, "a JSON object", type(meta).__name__)
    width = integer_field(meta, "width", camera_path)
    height = integer_field(meta, "height", camera_path)
    try:
        intrinsics = CameraIntrinsics(width, height, *(
            number_field(meta, k, camera_path, positive=k in ("fx", "fy"))
            for k in ("fx", "fy", "cx", "cy")))
    except InputError as err:
        raise InputError(camera_path, err.field, err.expected, err.got) from None
    depth_scale = DEFAULT_DEPTH_SCALE
    if "depth_scale" in meta:
        depth_scale = number_field(meta, "depth_scale", camera_path, positive=True)
    T = np.eye(4)
    if meta.get("T_world_camera") is not None:
        T = check_pose(matrix_field(meta["T_world_camera"], (4, 4), camera_path,
                                    "T_world_camera"), source=src)
    tool = meta.get("tool")
    if tool is not None:
        if not isinstance(tool, str):
            raise InputError(camera_path, "tool", "a tool name (string)", tool)
        check_tool(tool, source=src)
    tasks = meta.get("tasks") or []
    if not isinstance(tasks, list) or not all(isinstance(t, str) for t in tasks):
        raise InputError(camera_path, "tasks", "a list of task names", tasks)
    for t in tasks:
        check_task(t, source=src, field="tasks")
    capture_id = check_capture_id(meta.get("capture_id") or folder.name, source=src)
    origin = meta.get("origin")
    if origin is not None and not isinstance(origin, dict):
        raise InputError(camera_path, "origin", "an object (where the frame was recorded)",
                         origin)
    return CaptureMeta(folder, intrinsics, depth_scale, T, tool, tuple(tasks), capture_id,
                       origin)


def load_capture_folder(folder: str | Path, meta: CaptureMeta | None = None) -> RGBDCapture:
    """Read a capture folder (``meta``: its already-read ``camera.json``)."""
    meta = meta or read_capture_meta(folder)
    intr = meta.intrinsics
    size = (intr.width, intr.height)  # camera.json's: checked in each header before decoding
    color = read_color(find_color(meta.folder), expect_size=size)
    depth = read_depth_png(meta.folder / DEPTH_PNG, meta.depth_scale, expect_size=size)
    return RGBDCapture(color, depth, intr, meta.T_world_camera, meta.tool, meta.tasks,
                       capture_id=meta.capture_id, source=str(meta.camera_path),
                       depth_source=str(meta.folder / DEPTH_PNG), origin=meta.origin)


def save_capture(capture: RGBDCapture, folder: str | Path, *,
                 depth_scale: float = DEFAULT_DEPTH_SCALE) -> Path:
    """Write ``capture`` as a capture folder (colour PNG, 16-bit depth PNG, camera.json).

    The folder is written beside its place and swapped in whole when complete: an
    interrupted save leaves the previous folder as it was, and no file of a previous capture
    is left in the new one.
    """
    final = Path(folder)
    if final.exists() and not final.is_dir():
        raise InputError(final, None, "a capture folder to write", "an existing file")
    final.parent.mkdir(parents=True, exist_ok=True)
    folder = _folder_beside(final, "new")
    try:
        _write_capture(capture, folder, depth_scale)
        if final.exists():
            old = _folder_beside(final, "old")
            os.replace(final, old / final.name)
            os.replace(folder, final)
            shutil.rmtree(old)
        else:
            os.replace(folder, final)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    return final


def _folder_beside(final: Path, tag: str) -> Path:
    """A new, empty, hidden folder next to ``final`` (made with the usual permissions)."""
    while True:
        path = final.parent / f".{final.name}.{tag}.{os.urandom(4).hex()}"
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue


def _write_capture(capture: RGBDCapture, folder: Path, depth_scale: float) -> None:
    scaled = np.nan_to_num(capture.depth_m, nan=0.0) * depth_scale
    depth_u16 = np.where((scaled > 0.5) & (scaled < 65535.5), np.round(scaled), 0).astype(
        np.uint16)
    write_image(folder / "color.png", capture.color)
    write_image(folder / DEPTH_PNG, depth_u16)
    intr = capture.intrinsics
    meta: dict[str, Any] = {
        "width": intr.width, "height": intr.height,
        "fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy,
        "depth_scale": depth_scale,
        "T_world_camera": capture.T_world_camera.tolist(),
        "capture_id": capture.capture_id,
    }
    if capture.tool is not None:
        meta["tool"] = capture.tool
    if capture.tasks:
        meta["tasks"] = list(capture.tasks)
    if capture.origin is not None:
        meta["origin"] = capture.origin
    write_json(folder / CAMERA_JSON, meta)
