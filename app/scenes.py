"""The review folder's scenes: the scan (``camera.json`` only), the scene × task pairs to review,
a bounded cache of decoded captures, and a capture's point cloud for display and picking."""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaafdex_core.capture import (
    CaptureMeta,
    RGBDCapture,
    is_capture_folder,
    load_capture_folder,
    read_capture_meta,
)
from gaafdex_core.errors import InputError
from gaafdex_core.geometry import (
    backproject_pixels,
    pick_along_ray,
    point_cloud,
    transform_point,
    transform_points,
)
from gaafdex_core.render import ColorMode, blend_heat
from gaafdex_core.taxonomy import TASKS, tasks_for_tool

DEFAULT_MAX_POINTS = 100_000
DEFAULT_CACHED_CAPTURES = 8


@dataclass(frozen=True)
class SceneEntry:
    """A capture folder of the scene list; ``error`` says why it cannot be read."""

    folder: Path
    capture_id: str
    meta: CaptureMeta | None = None
    error: str | None = None

    @property
    def tool(self) -> str | None:
        """The tool the capture shows, when its ``camera.json`` names one."""
        return self.meta.tool if self.meta else None

    @property
    def tasks(self) -> tuple[str, ...]:
        """The tasks its ``camera.json`` names."""
        return self.meta.tasks if self.meta else ()

    def review_tasks(self) -> tuple[str, ...]:
        """The tasks to review: the capture's own, else its tool's, else all six."""
        if self.error:
            return ()
        return self.tasks or (tuple(tasks_for_tool(self.tool)) if self.tool else TASKS)

    def task_choices(self) -> list[str]:
        """Every task, those of the capture and of its tool first."""
        first = list(dict.fromkeys([*self.tasks, *(tasks_for_tool(self.tool)
                                                   if self.tool else [])]))
        return first + [t for t in TASKS if t not in first]


def scan_scenes(folder: Path) -> list[SceneEntry]:
    """Every capture folder below ``folder``, from its ``camera.json`` alone (the images are
    decoded when a scene is opened). A folder whose ``camera.json`` is broken is listed with
    its error; two folders with the same capture id are refused, naming both (records are
    keyed by it)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "--scenes", "a folder of capture folders", "no such folder")
    out: list[SceneEntry] = []
    seen: dict[str, Path] = {}
    with os.scandir(folder) as it:  # os.scandir: a stat less per entry than Path.iterdir
        names = sorted(e.name for e in it if e.is_dir())
    for sub in (folder / n for n in names if is_capture_folder(folder / n)):
        try:
            meta = read_capture_meta(sub)
        except InputError as err:
            out.append(SceneEntry(sub, sub.name, error=str(err)))
            continue
        if meta.capture_id in seen:
            raise InputError(meta.camera_path, "capture_id", "an id no other capture folder "
                             f"has (records are keyed by it; {seen[meta.capture_id]} has it "
                             "too)", meta.capture_id)
        seen[meta.capture_id] = sub
        out.append(SceneEntry(sub, meta.capture_id, meta))
    if not out:
        raise InputError(folder, "--scenes", "at least one capture folder (with camera.json)",
                         "none")
    return out


def review_pairs(scenes: list[SceneEntry]) -> list[tuple[int, str]]:
    """Every (scene index, task) to review, in scene order."""
    return [(i, t) for i, e in enumerate(scenes) for t in e.review_tasks()]


def _without_traceback(err: InputError) -> InputError:
    """A fresh copy of ``err``: a raised error's traceback holds the frames (and data) of the
    call that raised it, so the cache keeps, and raises again, copies."""
    return InputError(err.source, err.field, err.expected, err.got)


class CaptureCache:
    """Decoded captures, the ``capacity`` most recently used (shared by every tab and the
    prefetch); each is decoded once while it stays in the cache. A capture whose images
    cannot be read is remembered with its error."""

    def __init__(self, capacity: int = DEFAULT_CACHED_CAPTURES) -> None:
        assert capacity >= 1, "capacity should be at least 1"
        self.capacity = capacity
        self._items: OrderedDict[Path, RGBDCapture] = OrderedDict()
        self._errors: dict[Path, InputError] = {}
        self._lock = threading.Lock()

    def error(self, entry: SceneEntry) -> str | None:
        """Why the entry cannot be opened, as far as is known (None: it can, or not tried)."""
        known = self._errors.get(entry.folder)
        return entry.error or (None if known is None else str(known))

    def get(self, entry: SceneEntry) -> RGBDCapture:
        """The entry's capture (an unreadable one raises :class:`InputError`; one that failed
        before raises that error again, whole, whichever thread met it first)."""
        if entry.error:
            raise InputError(entry.folder, None, "a readable capture", entry.error)
        known = self._errors.get(entry.folder)
        if known is not None:
            raise _without_traceback(known)
        with self._lock:
            hit = self._items.get(entry.folder)
            if hit is not None:
                self._items.move_to_end(entry.folder)
                return hit
        try:
            capture = load_capture_folder(entry.folder, entry.meta)
        except InputError as err:
            self._errors[entry.folder] = _without_traceback(err)
            raise
        with self._lock:
            self._items[entry.folder] = capture
            self._items.move_to_end(entry.folder)
            while len(self._items) > self.capacity:
                self._items.popitem(last=False)
        return capture

    def __len__(self) -> int:
        return len(self._items)


class SceneCloud:
    """A capture's point cloud for display and picking.

    Display: a deterministic subset of at most ``max_points`` valid pixels, back-projected
    into the world frame. Picking: the full cloud, in the camera frame, built on the first
    click (a click ray is moved into the camera frame instead of the cloud into the world).
    """

    def __init__(self, capture: RGBDCapture, max_points: int = DEFAULT_MAX_POINTS) -> None:
        valid = np.flatnonzero(np.isfinite(capture.depth_m).ravel())
        if valid.size == 0:
            raise InputError(capture.source, "depth", "some valid depth pixels", "none")
        if valid.size > max_points:
            valid = valid[np.linspace(0, valid.size - 1, max_points).round().astype(np.int64)]
        v, u = np.divmod(valid, capture.width)
        self.capture = capture
        self.pixels = np.stack([u, v], axis=-1).astype(np.int32)  # displayed points' (u, v)
        cam = backproject_pixels(capture.depth_m, u, v, capture.intrinsics)
        self.points = transform_points(capture.T_world_camera, cam).astype(np.float32)
        self.rgb = capture.color[v, u]
        self._full: tuple[np.ndarray, np.ndarray] | None = None

    def colors(self, heatmap: np.ndarray, mode: ColorMode, opacity: float) -> np.ndarray:
        """The displayed points' colours in a colour mode."""
        return blend_heat(self.rgb, heatmap[self.pixels[:, 1], self.pixels[:, 0]], mode,
                          opacity)

    def full_cloud(self) -> tuple[np.ndarray, np.ndarray]:
        """Every valid pixel: camera-frame points N×3 and their (u, v)."""
        if self._full is None:
            pc = point_cloud(self.capture)
            self._full = (pc.points, pc.pixels)
        return self._full

    def pick(self, origin_world: np.ndarray, direction_world: np.ndarray
             ) -> tuple[int, int] | None:
        """The pixel (u, v) of the cloud point a world-frame click ray hits (None if none;
        :func:`~gaafdex_core.geometry.pick_along_ray`)."""
        T_cw = np.linalg.inv(self.capture.T_world_camera)
        origin = transform_point(T_cw, origin_world)
        direction = T_cw[:3, :3] @ np.asarray(direction_world, np.float64)
        points, pixels = self.full_cloud()
        hit = pick_along_ray(points, origin, direction)
        return None if hit is None else (int(pixels[hit][0]), int(pixels[hit][1]))
