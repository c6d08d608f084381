"""Geometry: back-projection and projection, rigid transforms, rotations, point clouds, voxels,
and picking a point along a ray.

Conventions (DESIGN.md §3): metres; OpenCV camera frame (x right, y down, z forward);
``T_a_b`` maps frame-b points into frame a; quaternions are wxyz unless a name says xyzw.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Literal

import numpy as np
from scipy.spatial.transform import Rotation

if TYPE_CHECKING:
    from gaafdex_core.capture import CameraIntrinsics, RGBDCapture

Frame = Literal["camera", "world"]


# ---------------------------------------------------------------------------- transforms


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Map points (…×3) from frame b into frame a."""
    T = np.asarray(T_a_b)
    return np.asarray(points_b) @ T[:3, :3].T + T[:3, 3]


def transform_point(T_a_b: np.ndarray, point_b: np.ndarray) -> np.ndarray:
    """Map one 3-vector from frame b into frame a."""
    return transform_points(T_a_b, np.asarray(point_b, dtype=np.float64)[None])[0]


def pose(R: np.ndarray | None = None, t: np.ndarray | tuple[float, float, float] = (0, 0, 0)
         ) -> np.ndarray:
    """The 4×4 transform with rotation ``R`` (identity when None) and translation ``t``."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = t
    return T


def quat_xyzw_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """3×3 rotation of a unit quaternion in (x, y, z, w) order (TUM, ROS)."""
    return Rotation.from_quat(np.asarray(q_xyzw, dtype=np.float64)).as_matrix()


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """3×3 rotation by ``angle`` radians about the unit vector ``axis`` (Rodrigues' formula
    written out: forward kinematics calls it per joint, where scipy's object costs more)."""
    x, y, z = axis
    c, s = np.cos(angle), np.sin(angle)
    C = 1.0 - c
    return np.array([
        [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
        [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
        [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
    ])


# ---------------------------------------------------------------------------- cameras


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


# ---------------------------------------------------------------------------- point clouds


@dataclass
class PointCloud:
    """Back-projected points: ``points`` N×3 metres, ``colors`` N×3 uint8, ``pixels`` N×2 (u, v)."""

    points: np.ndarray
    colors: np.ndarray
    pixels: np.ndarray
    frame: Frame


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
                frame: Frame = "camera") -> PointCloud:
    """The capture's valid depth pixels as a coloured point cloud.

    ``stride`` keeps every stride-th row and column; ``voxel_m`` then averages the points
    (and colours) of each voxel of that edge length, keeping the pixel of its first point.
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


def pick_along_ray(points: np.ndarray, origin: np.ndarray, direction: np.ndarray, *,
                   cones: tuple[float, ...] = (0.002, 0.004, 0.008, 0.016),
                   min_radius_m: float = 0.0015, layer_m: float = 0.01) -> int | None:
    """The index of the point (N×3) a ray hits, or None.

    Of the points within ``max(min_radius_m, cone × distance)`` of the ray, for the narrowest
    cone of ``cones`` that holds any (dense clouds pick precisely, sparse or holed ones still
    pick): those within ``layer_m`` of the nearest along the ray (the front surface), and of
    those the one closest to the ray. ``origin`` and ``direction`` are in the points' frame.
    """
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    rel = np.asarray(points, np.float64) - np.asarray(origin, np.float64)
    t = rel @ d
    perp = np.linalg.norm(rel - t[:, None] * d, axis=1)
    ahead = t > 0
    for cone in cones:
        near = np.flatnonzero(ahead & (perp <= np.maximum(min_radius_m, cone * t)))
        if near.size:
            front = near[t[near] <= t[near].min() + layer_m]
            return int(front[np.argmin(perp[front])])
    return None


def take_rows(array: np.ndarray, index: np.ndarray, lead: int = 2) -> np.ndarray:
    """``array``'s entries at ``index`` over its first ``lead`` axes flattened (a bool mask
    of those axes' shape, which sets ``lead``, or flat indices): ``array[mask]``'s values,
    gathered with ``np.take``, several times faster than NumPy's boolean indexing of an
    H×W×C image."""
    if index.dtype == bool:
        lead, index = index.ndim, np.flatnonzero(index)
    return np.take(array.reshape(-1, *array.shape[lead:]), index, axis=0)
