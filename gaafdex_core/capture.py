"""RGB-D captures: the RGBDCapture value, its folder format, importers, and back-projection.

Conventions (DESIGN.md §3–4): colour is H×W×3 uint8 RGB; depth in memory is float32 metres with
NaN where invalid; the camera frame is OpenCV's (x right, y down, z forward);
``T_world_camera`` maps camera-frame points into the world frame.

Supported sources, detected by :func:`import_capture`:

- the project's capture folder (``color.png|jpg``, ``depth.png``, ``camera.json``);
- GraspNet-style folders (``color.png``, ``depth.png``, ``meta.mat`` with ``intrinsic_matrix``
  and ``factor_depth``);
- Open3D's RealSense recorder layout (``color/``, ``depth/``, ``camera_intrinsic.json``);
- TUM RGB-D folders (``rgb.txt``, ``depth.txt``, optional ``groundtruth.txt``);
- ``.npz`` files with an RGB image, a depth map and a 3×3 K.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from gaafdex_core.errors import InputError
from gaafdex_core.taxonomy import check_task, check_tool

CAMERA_JSON = "camera.json"
DEFAULT_DEPTH_SCALE = 1000.0
#: TUM RGB-D publishes no intrinsics inside its folders; these are its documented defaults
#: ("ROS default" calibration) and its depth factor (5000 per metre).
TUM_DEFAULT_INTRINSICS = {"fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5}
TUM_DEPTH_SCALE = 5000.0
TUM_MAX_DT_S = 0.02

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"IEND\xaeB`\x82"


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
            if not math.isfinite(value) or value <= 0:
                raise InputError(None, name, "a positive finite number", value)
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
    source: str | None = None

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
        T = np.asarray(self.T_world_camera, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)) or not np.allclose(
            T[3], [0, 0, 0, 1]
        ):
            raise InputError(src, "T_world_camera", "a finite 4×4 rigid transform",
                             T.tolist() if T.size <= 16 else f"shape {T.shape}")
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
            raise InputError(src, "T_world_camera", "a rotation in its upper-left 3×3",
                             R.tolist())
        self.T_world_camera = T
        if self.tool is not None:
            check_tool(self.tool, source=src)
        self.tasks = tuple(check_task(t, source=src, field="tasks") for t in self.tasks)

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


# ---------------------------------------------------------------------------- image files


def read_image_file(path: Path, *, field_name: str, flags: int) -> np.ndarray:
    """Read a PNG or JPEG with OpenCV after checking that the file is whole.

    OpenCV returns a partial image (JPEG) or prints to stderr (PNG) on a truncated file, so
    the file's start and end markers are checked first and the error names the file.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(path, field_name, "an existing image file", "no such file") from None
    except OSError as err:
        raise InputError(path, field_name, "a readable image file", str(err)) from None
    suffix = path.suffix.lower()
    if data.startswith(_PNG_MAGIC):
        if not data.rstrip(b"\0").endswith(_PNG_END):
            raise InputError(path, field_name, "a complete PNG file", "a truncated PNG (no IEND)")
    elif data.startswith(b"\xff\xd8"):
        if not data.rstrip(b"\0").endswith(b"\xff\xd9"):
            raise InputError(path, field_name, "a complete JPEG file",
                             "a truncated JPEG (no end marker)")
    else:
        raise InputError(path, field_name, f"a PNG or JPEG file (from its suffix '{suffix}')",
                         "an unrecognised file header")
    image = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if image is None:
        raise InputError(path, field_name, "an image OpenCV can decode", "undecodable data")
    return image


def read_color(path: Path) -> np.ndarray:
    """An 8-bit colour image file as H×W×3 uint8 RGB."""
    image = read_image_file(path, field_name="color", flags=cv2.IMREAD_UNCHANGED)
    if image.dtype != np.uint8:
        raise InputError(path, "color", "an 8-bit colour image", f"{image.dtype} pixels")
    if image.ndim == 2:
        return np.ascontiguousarray(np.repeat(image[:, :, None], 3, axis=2))
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_depth_png(path: Path, depth_scale: float) -> np.ndarray:
    """A 16-bit depth PNG (value / depth_scale = metres, 0 = invalid) as float32 metres."""
    image = read_image_file(path, field_name="depth", flags=cv2.IMREAD_UNCHANGED)
    if image.ndim != 2:
        raise InputError(path, "depth", "a single-channel 16-bit depth image",
                         f"{image.shape[2]} channels")
    if image.dtype != np.uint16:
        raise InputError(path, "depth", "a 16-bit depth image (uint16)",
                         f"{image.dtype} pixels (an 8-bit PNG cannot hold depth)")
    depth = image.astype(np.float32) / np.float32(depth_scale)
    depth[image == 0] = np.nan
    return depth


_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write a file atomically: a temporary file beside it, fsync, rename, fsync the folder
    (a crash leaves the old file or the new one, never a torn one)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def write_png(path: Path, image: np.ndarray) -> None:
    """Write an image array as PNG atomically (RGB arrays are converted to OpenCV's BGR)."""
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"{path}: OpenCV could not encode the image")
    atomic_write_bytes(Path(path), buf.tobytes())


def write_jpeg(path: Path, image: np.ndarray, *, quality: int = 92) -> None:
    """Write an RGB image as JPEG atomically."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise OSError(f"{path}: OpenCV could not encode the image")
    atomic_write_bytes(Path(path), buf.tobytes())


def write_image(path: Path, image: np.ndarray) -> None:
    """Write an image as JPEG (``.jpg``/``.jpeg``) or PNG (anything else), atomically."""
    if Path(path).suffix.lower() in (".jpg", ".jpeg"):
        write_jpeg(path, image)
    else:
        write_png(path, image)


def write_json(path: Path, obj: Any) -> None:
    """Write JSON atomically (temporary file, fsync, rename)."""
    atomic_write_bytes(Path(path), (json.dumps(obj, indent=2) + "\n").encode())


def read_json(path: Path, *, field_name: str = "json") -> Any:
    """Read a JSON file; a missing or malformed one raises :class:`InputError`."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(path, field_name, "an existing JSON file", "no such file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(path, field_name, "valid JSON", str(err)) from None


# ---------------------------------------------------------------------------- field parsing


def _number(obj: dict, key: str, source: Path, *, positive: bool = False) -> float:
    if key not in obj:
        raise InputError(source, key, "a number", "the field is missing")
    value = obj[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(source, key, "a finite number", value)
    if positive and value <= 0:
        raise InputError(source, key, "a positive number", value)
    return float(value)


def _integer(obj: dict, key: str, source: Path) -> int:
    value = _number(obj, key, source, positive=True)
    if value != int(value):
        raise InputError(source, key, "a positive integer", obj[key])
    return int(value)


def _matrix(value: Any, shape: tuple[int, int], source: Path, key: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(source, key, f"a {shape[0]}×{shape[1]} numeric matrix", value) from None
    if array.size == shape[0] * shape[1]:
        array = array.reshape(shape)
    if array.shape != shape or not np.all(np.isfinite(array)):
        raise InputError(source, key, f"a finite {shape[0]}×{shape[1]} matrix (row-major)", value)
    return array


# ---------------------------------------------------------------------------- capture folders


def _find_color(folder: Path) -> Path:
    for name in ("color.png", "color.jpg", "color.jpeg"):
        if (folder / name).exists():
            return folder / name
    raise InputError(folder, "color", "color.png or color.jpg in the capture folder",
                     "neither file")


def load_capture_folder(folder: Path) -> RGBDCapture:
    """Read a capture in the project's own folder format (DESIGN.md §4)."""
    folder = Path(folder)
    camera_path = folder / CAMERA_JSON
    meta = read_json(camera_path, field_name="camera.json")
    if not isinstance(meta, dict):
        raise InputError(camera_path, None, "a JSON object", type(meta).__name__)
    width, height = _integer(meta, "width", camera_path), _integer(meta, "height", camera_path)
    try:
        intrinsics = CameraIntrinsics(width, height, *(
            _number(meta, k, camera_path, positive=k in ("fx", "fy"))
            for k in ("fx", "fy", "cx", "cy")))
    except InputError as err:
        raise InputError(camera_path, err.field, err.expected, err.got) from None
    depth_scale = DEFAULT_DEPTH_SCALE
    if "depth_scale" in meta:
        depth_scale = _number(meta, "depth_scale", camera_path, positive=True)
    T = np.eye(4)
    if meta.get("T_world_camera") is not None:
        T = _matrix(meta["T_world_camera"], (4, 4), camera_path, "T_world_camera")
    tool = meta.get("tool")
    if tool is not None and not isinstance(tool, str):
        raise InputError(camera_path, "tool", "a tool name (string)", tool)
    tasks = meta.get("tasks") or []
    if not isinstance(tasks, list) or not all(isinstance(t, str) for t in tasks):
        raise InputError(camera_path, "tasks", "a list of task names", tasks)
    color_path = _find_color(folder)
    color = read_color(color_path)
    depth = read_depth_png(folder / "depth.png", depth_scale)
    if depth.shape != color.shape[:2]:
        raise InputError(folder / "depth.png", "depth",
                         f"the colour image's size {color.shape[1]}×{color.shape[0]} (W×H)",
                         f"{depth.shape[1]}×{depth.shape[0]}")
    if color.shape[:2] != (height, width):
        raise InputError(camera_path, "width/height",
                         f"the image's size {color.shape[1]}×{color.shape[0]}",
                         f"{width}×{height}")
    return RGBDCapture(color, depth, intrinsics, T, tool, tuple(tasks),
                       capture_id=str(meta.get("capture_id") or folder.name),
                       source=str(camera_path))


def save_capture(capture: RGBDCapture, folder: Path, *, depth_scale: float = DEFAULT_DEPTH_SCALE
                 ) -> Path:
    """Write ``capture`` as a capture folder (colour PNG, 16-bit depth PNG, camera.json)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    scaled = np.nan_to_num(capture.depth_m, nan=0.0) * depth_scale
    depth_u16 = np.where((scaled > 0.5) & (scaled < 65535.5), np.round(scaled), 0).astype(
        np.uint16)
    write_png(folder / "color.png", capture.color)
    write_png(folder / "depth.png", depth_u16)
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
    write_json(folder / CAMERA_JSON, meta)
    return folder


# ---------------------------------------------------------------------------- importers


def _import_graspnet(folder: Path) -> RGBDCapture:
    import scipy.io

    meta_path = folder / "meta.mat"
    try:
        meta = scipy.io.loadmat(str(meta_path))
    except (ValueError, OSError, TypeError) as err:
        raise InputError(meta_path, None, "a MATLAB v5 .mat file", str(err)) from None
    for key in ("intrinsic_matrix", "factor_depth"):
        if key not in meta:
            raise InputError(meta_path, key, "a variable in the .mat file", "it is missing")
    factor = np.asarray(meta["factor_depth"], dtype=np.float64).ravel()
    if factor.size != 1 or not np.isfinite(factor[0]) or factor[0] <= 0:
        raise InputError(meta_path, "factor_depth", "one positive number", factor.tolist())
    color = read_color(_find_color(folder))
    depth = read_depth_png(folder / "depth.png", float(factor[0]))
    if depth.shape != color.shape[:2]:
        raise InputError(folder / "depth.png", "depth",
                         f"the colour image's size {color.shape[1]}×{color.shape[0]}",
                         f"{depth.shape[1]}×{depth.shape[0]}")
    intrinsics = CameraIntrinsics.from_K(meta["intrinsic_matrix"], color.shape[1],
                                         color.shape[0], source=str(meta_path),
                                         field_name="intrinsic_matrix")
    return RGBDCapture(color, depth, intrinsics, capture_id=folder.name, source=str(meta_path))


def _import_realsense_recorder(folder: Path, frame: int) -> RGBDCapture:
    intr_path = folder / "camera_intrinsic.json"
    meta = read_json(intr_path, field_name="camera_intrinsic.json")
    if not isinstance(meta, dict):
        raise InputError(intr_path, None, "a JSON object", type(meta).__name__)
    width, height = _integer(meta, "width", intr_path), _integer(meta, "height", intr_path)
    if "intrinsic_matrix" not in meta:
        raise InputError(intr_path, "intrinsic_matrix", "9 numbers (column-major 3×3)",
                         "the field is missing")
    # Open3D writes PinholeCameraIntrinsic matrices column-major.
    K = _matrix(meta["intrinsic_matrix"], (3, 3), intr_path, "intrinsic_matrix").T
    depth_scale = DEFAULT_DEPTH_SCALE
    if "depth_scale" in meta:
        depth_scale = _number(meta, "depth_scale", intr_path, positive=True)
    colors = sorted(p for p in (folder / "color").iterdir() if p.suffix.lower() in
                    (".jpg", ".jpeg", ".png"))
    depths = sorted(p for p in (folder / "depth").iterdir() if p.suffix.lower() == ".png")
    if not colors or len(colors) != len(depths):
        raise InputError(folder, "color/, depth/", "the same number (≥ 1) of colour and depth "
                         "frames", f"{len(colors)} colour, {len(depths)} depth")
    if not 0 <= frame < len(colors):
        raise InputError(folder, "frame", f"a frame index 0…{len(colors) - 1}", frame)
    color = read_color(colors[frame])
    depth = read_depth_png(depths[frame], depth_scale)
    if depth.shape != color.shape[:2]:
        raise InputError(depths[frame], "depth",
                         f"the colour image's size {color.shape[1]}×{color.shape[0]}",
                         f"{depth.shape[1]}×{depth.shape[0]}")
    intrinsics = CameraIntrinsics.from_K(K, width, height, source=str(intr_path),
                                         field_name="intrinsic_matrix")
    return RGBDCapture(color, depth, intrinsics, capture_id=f"{folder.name}_{frame:06d}",
                       source=str(colors[frame]))


def _read_tum_list(path: Path) -> list[tuple[float, list[str]]]:
    rows = []
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise InputError(path, None, "an existing TUM list file", "no such file") from None
    for lineno, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        try:
            rows.append((float(parts[0]), parts[1:]))
        except ValueError:
            raise InputError(path, f"line {lineno}", "a timestamp then values", line) from None
    return rows


def _nearest(stamps: np.ndarray, t: float) -> int:
    return int(np.argmin(np.abs(stamps - t)))


def _quat_xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _import_tum(folder: Path, frame: int, intrinsics: dict[str, float] | None) -> RGBDCapture:
    rgb = _read_tum_list(folder / "rgb.txt")
    dep = _read_tum_list(folder / "depth.txt")
    if not rgb or not dep:
        raise InputError(folder, "rgb.txt/depth.txt", "at least one frame in each",
                         f"{len(rgb)} colour, {len(dep)} depth")
    dep_t = np.array([t for t, _ in dep])
    pairs = []
    for t, values in rgb:
        j = _nearest(dep_t, t)
        if abs(dep_t[j] - t) <= TUM_MAX_DT_S:
            pairs.append((t, values[0], dep[j][1][0]))
    if not pairs:
        raise InputError(folder, "timestamps", f"colour and depth frames within {TUM_MAX_DT_S} s "
                         "of each other", "no matching pair")
    if not 0 <= frame < len(pairs):
        raise InputError(folder, "frame", f"a frame index 0…{len(pairs) - 1}", frame)
    t, color_rel, depth_rel = pairs[frame]
    color = read_color(folder / color_rel)
    depth = read_depth_png(folder / depth_rel, TUM_DEPTH_SCALE)
    if depth.shape != color.shape[:2]:
        raise InputError(folder / depth_rel, "depth",
                         f"the colour image's size {color.shape[1]}×{color.shape[0]}",
                         f"{depth.shape[1]}×{depth.shape[0]}")
    k = dict(TUM_DEFAULT_INTRINSICS, **(intrinsics or {}))
    T = np.eye(4)
    gt_path = folder / "groundtruth.txt"
    if gt_path.exists():
        gt = _read_tum_list(gt_path)
        if gt:
            gt_t = np.array([s for s, _ in gt])
            j = _nearest(gt_t, t)
            if abs(gt_t[j] - t) <= TUM_MAX_DT_S:
                try:
                    v = np.array([float(x) for x in gt[j][1][:7]])
                except ValueError:
                    raise InputError(gt_path, "pose", "tx ty tz qx qy qz qw",
                                     gt[j][1]) from None
                if v.size != 7:
                    raise InputError(gt_path, "pose", "tx ty tz qx qy qz qw", gt[j][1])
                T[:3, :3] = _quat_xyzw_to_matrix(v[3:])
                T[:3, 3] = v[:3]
    intr = CameraIntrinsics(color.shape[1], color.shape[0], k["fx"], k["fy"], k["cx"], k["cy"])
    return RGBDCapture(color, depth, intr, T, capture_id=f"{folder.name}_{t:.6f}",
                       source=str(folder / color_rel))


_NPZ_COLOR_KEYS = ("image", "color", "rgb")
_NPZ_DEPTH_KEYS = ("depth", "depth_m")
_NPZ_K_KEYS = ("intrinsics_matrix", "K", "intrinsics", "camera_matrix")


def _import_npz(path: Path) -> RGBDCapture:
    try:
        data = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as err:
        raise InputError(path, None, "a NumPy .npz archive (no pickled objects)",
                         str(err)) from None
    with data:
        keys = set(data.files)

        def pick(names: tuple[str, ...], what: str) -> np.ndarray:
            for name in names:
                if name in keys:
                    try:
                        return data[name]
                    except ValueError as err:  # object arrays need pickle: refuse them
                        raise InputError(path, name, f"a numeric {what} array",
                                         str(err)) from None
            raise InputError(path, "/".join(names), f"a {what} array under one of these keys",
                             f"keys {sorted(keys)}")

        color = pick(_NPZ_COLOR_KEYS, "colour image")
        depth = pick(_NPZ_DEPTH_KEYS, "depth map")
        K = pick(_NPZ_K_KEYS, "3×3 camera matrix")
        depth_scale = float(data["depth_scale"]) if "depth_scale" in keys else None
        T = data["T_world_camera"] if "T_world_camera" in keys else np.eye(4)
    if color.ndim != 3 or color.shape[2] not in (3, 4):
        raise InputError(path, "image", "an H×W×3 RGB image", f"shape {color.shape}")
    if color.dtype != np.uint8:
        if np.issubdtype(color.dtype, np.floating) and np.nanmax(color) <= 1.0:
            color = np.round(np.clip(color, 0, 1) * 255)
        color = color.astype(np.uint8)
    color = np.ascontiguousarray(color[:, :, :3])
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[:, :, 0]
    if depth.shape != color.shape[:2]:
        raise InputError(path, "depth", f"the colour image's size {color.shape[1]}×"
                         f"{color.shape[0]} (W×H)",
                         f"{depth.shape[1] if depth.ndim > 1 else '?'}×{depth.shape[0]}")
    if np.issubdtype(depth.dtype, np.integer):
        if depth_scale is None:
            raise InputError(path, "depth_scale", "a depth_scale entry for integer depth",
                             f"{depth.dtype} depth and no depth_scale")
        depth = np.where(depth > 0, depth.astype(np.float32) / depth_scale, np.nan)
    T = _matrix(T, (4, 4), path, "T_world_camera")
    intr = CameraIntrinsics.from_K(K, color.shape[1], color.shape[0], source=str(path),
                                   field_name="K")
    return RGBDCapture(color, depth.astype(np.float32), intr, T, capture_id=path.stem,
                       source=str(path))


CaptureFormat = Literal["capture", "graspnet", "realsense", "tum", "npz"]


def detect_format(src: Path) -> CaptureFormat:
    """Which supported capture format ``src`` is in; raises :class:`InputError` if none."""
    src = Path(src)
    if src.is_file() and src.suffix == ".npz":
        return "npz"
    if src.is_dir():
        if (src / CAMERA_JSON).exists():
            return "capture"
        if (src / "meta.mat").exists():
            return "graspnet"
        if (src / "camera_intrinsic.json").exists() and (src / "color").is_dir():
            return "realsense"
        if (src / "rgb.txt").exists() and (src / "depth.txt").exists():
            return "tum"
    if not src.exists():
        raise InputError(src, None, "an existing capture file or folder", "no such path")
    raise InputError(src, None, "a capture folder (camera.json), a GraspNet folder (meta.mat), a "
                     "RealSense recorder folder (camera_intrinsic.json), a TUM folder (rgb.txt, "
                     "depth.txt) or an .npz file", "none of these")


def import_capture(src: Path, *, frame: int = 0,
                   tum_intrinsics: dict[str, float] | None = None) -> RGBDCapture:
    """Read any supported capture source (see the module docstring) into an RGBDCapture.

    ``frame`` picks the frame of a multi-frame source (RealSense recorder, TUM).
    """
    src = Path(src)
    fmt = detect_format(src)
    if fmt == "capture":
        return load_capture_folder(src)
    if fmt == "graspnet":
        return _import_graspnet(src)
    if fmt == "realsense":
        return _import_realsense_recorder(src, frame)
    if fmt == "tum":
        return _import_tum(src, frame, tum_intrinsics)
    return _import_npz(src)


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
    }


# ---------------------------------------------------------------------------- back-projection


@dataclass
class PointCloud:
    """Back-projected points: ``points`` N×3 metres, ``colors`` N×3 uint8, ``pixels`` N×2 (u, v)."""

    points: np.ndarray
    colors: np.ndarray
    pixels: np.ndarray
    frame: Literal["camera", "world"]


def backproject_pixels(depth_m: np.ndarray, u: np.ndarray, v: np.ndarray,
                       intrinsics: CameraIntrinsics) -> np.ndarray:
    """Camera-frame 3-D points (N×3, metres) of pixel columns ``u`` and rows ``v``."""
    z = depth_m[v, u].astype(np.float64)
    x = (u - intrinsics.cx) * z / intrinsics.fx
    y = (v - intrinsics.cy) * z / intrinsics.fy
    return np.stack([x, y, z], axis=-1)


def project_points(points_camera: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Pixel coordinates (N×2, u then v, float) of camera-frame points (N×3)."""
    p = np.asarray(points_camera, dtype=np.float64)
    z = p[:, 2]
    return np.stack([intrinsics.fx * p[:, 0] / z + intrinsics.cx,
                     intrinsics.fy * p[:, 1] / z + intrinsics.cy], axis=-1)


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Map N×3 points from frame b into frame a."""
    return points_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


@lru_cache(maxsize=8)
def _pixel_rays(intrinsics: CameraIntrinsics, stride: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per strided pixel (flattened): x/z and y/z factors (float32), and (u, v) int32."""
    u = np.arange(0, intrinsics.width, stride)
    v = np.arange(0, intrinsics.height, stride)
    uu, vv = np.meshgrid(u, v)
    rx = ((uu - intrinsics.cx) / intrinsics.fx).astype(np.float32).ravel()
    ry = ((vv - intrinsics.cy) / intrinsics.fy).astype(np.float32).ravel()
    uv = np.stack([uu.ravel(), vv.ravel()], axis=-1).astype(np.int32)
    for a in (rx, ry, uv):
        a.flags.writeable = False
    return rx, ry, uv


def point_cloud(capture: RGBDCapture, *, stride: int = 1, voxel_m: float | None = None,
                frame: Literal["camera", "world"] = "camera") -> PointCloud:
    """The capture's valid depth pixels as a coloured point cloud.

    ``stride`` keeps every stride-th row and column; ``voxel_m`` then averages the points
    (and colours) of each voxel of that edge length, keeping the pixel of its first point.
    numpy throughout: it measured faster than Open3D for both steps (benchmarks/geometry.py).
    """
    assert stride >= 1, "stride should be a positive integer"
    rx, ry, uv = _pixel_rays(capture.intrinsics, stride)
    z = capture.depth_m[::stride, ::stride].ravel()
    keep = np.flatnonzero(np.isfinite(z))
    z = z[keep]
    points = np.empty((keep.size, 3), dtype=np.float32)
    np.multiply(rx[keep], z, out=points[:, 0])
    np.multiply(ry[keep], z, out=points[:, 1])
    points[:, 2] = z
    colors = capture.color[::stride, ::stride].reshape(-1, 3)[keep]
    pixels = uv[keep]
    if voxel_m is not None and len(points):
        points, colors, pixels = voxel_downsample(points, colors, pixels, voxel_m)
    if frame == "world":
        points = transform_points(capture.T_world_camera, points).astype(np.float32)
    return PointCloud(points, colors, pixels, frame)


def voxel_downsample(points: np.ndarray, colors: np.ndarray, pixels: np.ndarray,
                     voxel_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Average points and colours per voxel; each voxel keeps the pixel of its first point."""
    assert voxel_m > 0, "voxel_m should be positive"
    k = np.floor(points / voxel_m).astype(np.int64)
    k -= k.min(axis=0)
    dims = k.max(axis=0) + 1
    key = (k[:, 0] * dims[1] + k[:, 1]) * dims[2] + k[:, 2]
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    start = np.flatnonzero(np.r_[True, sorted_key[1:] != sorted_key[:-1]])
    count = np.diff(np.r_[start, len(key)])[:, None]
    mean_points = np.add.reduceat(points[order].astype(np.float64), start, axis=0) / count
    mean_colors = np.add.reduceat(colors[order].astype(np.float64), start, axis=0) / count
    return (mean_points.astype(np.float32), np.round(mean_colors).astype(np.uint8),
            pixels[order[start]])
