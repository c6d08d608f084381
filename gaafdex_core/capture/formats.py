"""Importers of other capture formats into :class:`RGBDCapture`, detected by
:func:`import_capture`:

- the project's capture folder (``color.png|jpg``, ``depth.png``, ``camera.json``);
- GraspNet-style folders (``color.png``, ``depth.png``, ``meta.mat`` with ``intrinsic_matrix``
  and ``factor_depth``);
- Open3D's RealSense recorder layout (``color/``, ``depth/``, ``camera_intrinsic.json``);
- TUM RGB-D folders (``rgb.txt``, ``depth.txt``, optional ``groundtruth.txt``);
- ``.npz`` files with an RGB image, a depth map and a 3×3 K (never unpickled).
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Literal

import numpy as np

from gaafdex_core.capture.fields import check_same_size, integer_field, matrix_field, number_field
from gaafdex_core.capture.folder import (
    CAMERA_JSON,
    DEFAULT_DEPTH_SCALE,
    DEPTH_PNG,
    find_color,
    load_capture_folder,
)
from gaafdex_core.capture.rgbd import CameraIntrinsics, RGBDCapture, safe_capture_id
from gaafdex_core.errors import InputError
from gaafdex_core.geometry import quat_xyzw_to_matrix
from gaafdex_core.io import read_color, read_depth_png, read_json

#: TUM RGB-D publishes no intrinsics inside its folders; these are its documented defaults
#: ("ROS default" calibration) and its depth factor (5000 per metre).
TUM_DEFAULT_INTRINSICS = {"fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5}
TUM_DEPTH_SCALE = 5000.0
TUM_MAX_DT_S = 0.02

# ---------------------------------------------------------------------------- importers


def _import_graspnet(folder: Path) -> RGBDCapture:
    import scipy.io

    meta_path = folder / "meta.mat"
    try:
        meta = scipy.io.loadmat(str(meta_path))
    except Exception as err:  # scipy raises many kinds for a file that is not a .mat
        raise InputError(meta_path, None, "a MATLAB v5 .mat file",
                         f"{type(err).__name__}: {err}") from None
    for key in ("intrinsic_matrix", "factor_depth"):
        if key not in meta:
            raise InputError(meta_path, key, "a variable in the .mat file", "it is missing")
    factor = np.asarray(meta["factor_depth"], dtype=np.float64).ravel()
    if factor.size != 1 or not np.isfinite(factor[0]) or factor[0] <= 0:
        raise InputError(meta_path, "factor_depth", "one positive number", factor.tolist())
    color = read_color(find_color(folder))
    depth = read_depth_png(folder / DEPTH_PNG, float(factor[0]))
    check_same_size(folder / DEPTH_PNG, depth, color)
    intrinsics = CameraIntrinsics.from_K(meta["intrinsic_matrix"], color.shape[1],
                                         color.shape[0], source=str(meta_path),
                                         field_name="intrinsic_matrix")
    return RGBDCapture(color, depth, intrinsics, capture_id=safe_capture_id(folder.name),
                       source=str(meta_path))


def _import_realsense_recorder(folder: Path, frame: int) -> RGBDCapture:
    intr_path = folder / "camera_intrinsic.json"
    meta = read_json(intr_path, field_name="camera_intrinsic.json")
    if not isinstance(meta, dict):
        raise InputError(intr_path, None, "a JSON object", type(meta).__name__)
    width = integer_field(meta, "width", intr_path)
    height = integer_field(meta, "height", intr_path)
    if "intrinsic_matrix" not in meta:
        raise InputError(intr_path, "intrinsic_matrix", "9 numbers (column-major 3×3)",
                         "the field is missing")
    # Open3D writes PinholeCameraIntrinsic matrices column-major.
    K = matrix_field(meta["intrinsic_matrix"], (3, 3), intr_path, "intrinsic_matrix").T
    depth_scale = DEFAULT_DEPTH_SCALE
    if "depth_scale" in meta:
        depth_scale = number_field(meta, "depth_scale", intr_path, positive=True)
    for sub in ("color", "depth"):
        if not (folder / sub).is_dir():
            raise InputError(folder, f"{sub}/", "a folder of frames (Open3D's recorder layout)",
                             "no such folder")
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
    check_same_size(depths[frame], depth, color)
    intrinsics = CameraIntrinsics.from_K(K, width, height, source=str(intr_path),
                                         field_name="intrinsic_matrix")
    return RGBDCapture(color, depth, intrinsics,
                       capture_id=safe_capture_id(f"{folder.name}_{frame:06d}"),
                       source=str(colors[frame]))


def _read_tum_list(path: Path) -> list[tuple[float, list[str]]]:
    rows = []
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise InputError(path, None, "an existing TUM list file", "no such file") from None
    except UnicodeDecodeError as err:
        raise InputError(path, None, "a text (UTF-8) TUM list file", str(err)) from None
    for lineno, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        try:
            stamp = float(parts[0])
        except ValueError:
            raise InputError(path, f"line {lineno}", "a timestamp then values", line) from None
        if len(parts) < 2:
            raise InputError(path, f"line {lineno}", "a timestamp then values", line)
        rows.append((stamp, parts[1:]))
    return rows


def _nearest(stamps: np.ndarray, t: float) -> int:
    return int(np.argmin(np.abs(stamps - t)))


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
    check_same_size(folder / depth_rel, depth, color)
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
                T[:3, :3] = quat_xyzw_to_matrix(v[3:])
                T[:3, 3] = v[:3]
    intr = CameraIntrinsics(color.shape[1], color.shape[0], k["fx"], k["fy"], k["cx"], k["cy"])
    return RGBDCapture(color, depth, intr, T, capture_id=safe_capture_id(f"{folder.name}_{t:.6f}"),
                       source=str(folder / color_rel))


_NPZ_COLOR_KEYS = ("image", "color", "rgb")
_NPZ_DEPTH_KEYS = ("depth", "depth_m")
_NPZ_K_KEYS = ("intrinsics_matrix", "K", "intrinsics", "camera_matrix")


def _import_npz(path: Path) -> RGBDCapture:
    try:
        data = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as err:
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
        scale = data["depth_scale"] if "depth_scale" in keys else None
        T = data["T_world_camera"] if "T_world_camera" in keys else np.eye(4)
    for name, array in (("image", color), ("depth", depth), ("K", K), ("T_world_camera", T),
                        ("depth_scale", scale)):
        if array is not None and array.dtype.kind not in "iuf":  # no bool, complex, str
            raise InputError(path, name, "an array of real numbers", f"dtype {array.dtype}")
    depth_scale = None
    if scale is not None:
        if scale.size != 1 or not (np.isfinite(scale).all() and float(scale.ravel()[0]) > 0):
            raise InputError(path, "depth_scale", "one positive number", scale.tolist())
        depth_scale = float(scale.ravel()[0])
    if color.ndim != 3 or color.shape[2] not in (3, 4):
        raise InputError(path, "image", "an H×W×3 RGB image", f"shape {color.shape}")
    if color.dtype != np.uint8:
        if color.dtype.kind == "f" and not np.isfinite(color).all():
            raise InputError(path, "image", "finite colour values",
                             f"{int((~np.isfinite(color)).sum())} NaN or infinite")
        low, top = (float(color.min()), float(color.max())) if color.size else (0.0, 0.0)
        if color.dtype.kind == "f" and low >= 0 and top <= 1.0:
            color = np.round(color.astype(np.float64) * 255)
        elif low < 0 or top > 255:
            raise InputError(path, "image", "colour values 0…255 (or 0…1 as floats)",
                             f"{low:g}…{top:g}")
        color = color.astype(np.uint8)
    color = np.ascontiguousarray(color[:, :, :3])
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[:, :, 0]
    if depth.ndim != 2 or depth.shape != color.shape[:2]:
        raise InputError(path, "depth", f"an H×W depth map of the colour image's size "
                         f"{color.shape[1]}×{color.shape[0]} (W×H)", f"shape {depth.shape}")
    if np.issubdtype(depth.dtype, np.integer):
        if depth_scale is None:
            raise InputError(path, "depth_scale", "a depth_scale entry for integer depth",
                             f"{depth.dtype} depth and no depth_scale")
        depth = np.where(depth > 0, depth.astype(np.float32) / depth_scale, np.nan)
    with np.errstate(over="ignore"):  # beyond float32: infinite, so invalid depth
        depth = depth.astype(np.float32)
    T = matrix_field(T, (4, 4), path, "T_world_camera")
    intr = CameraIntrinsics.from_K(K, color.shape[1], color.shape[0], source=str(path),
                                   field_name="K")
    return RGBDCapture(color, depth, intr, T, capture_id=safe_capture_id(path.stem),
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
                     "depth.txt), an .npz file, or a bag (.bag, a ROS 2 bag folder: capture "
                     "import --out DIR)", "none of these")


def import_capture(src: Path, *, frame: int = 0,
                   tum_intrinsics: dict[str, float] | None = None) -> RGBDCapture:
    """Read any supported capture source (see the module docstring) into an RGBDCapture.

    ``frame`` picks the frame of a multi-frame source (RealSense recorder, TUM). A source
    without a single valid depth pixel is refused: nothing could be proposed on it.
    """
    src = Path(src)
    fmt = detect_format(src)
    if fmt == "capture":
        capture = load_capture_folder(src)
    elif fmt == "graspnet":
        capture = _import_graspnet(src)
    elif fmt == "realsense":
        capture = _import_realsense_recorder(src, frame)
    elif fmt == "tum":
        capture = _import_tum(src, frame, tum_intrinsics)
    else:
        capture = _import_npz(src)
    if not capture.valid_depth.any():
        raise InputError(capture.depth_source or capture.source, "depth",
                         "some valid depth (finite, positive)",
                         f"none of its {capture.depth_m.size:,} pixels")
    return capture

