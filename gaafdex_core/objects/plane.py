"""The support plane: the largest plane RANSAC finds in the capture's cloud (step 1 of
:mod:`gaafdex_core.objects`)."""

from __future__ import annotations

import numpy as np

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.objects.scene import ObjectParams, SupportPlane


def _pixel_points(capture: RGBDCapture) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices of the valid-depth pixels and their camera-frame points."""
    flat = np.flatnonzero(capture.valid_depth)
    v, u = np.divmod(flat, capture.width)
    K = capture.intrinsics
    z = capture.depth_m.ravel()[flat].astype(np.float64)
    pts = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], axis=1)
    return flat, pts


def _voxel_ids(pts: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """Each point's voxel index and one representative point (the mean) per voxel."""
    cells = np.floor(pts / voxel).astype(np.int64)
    _, inverse, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    centres = np.zeros((len(counts), 3))
    np.add.at(centres, inverse, pts)
    return inverse, centres / counts[:, None]


def _plane_basis(normal: np.ndarray) -> np.ndarray:
    """Two unit vectors spanning the plane (rows)."""
    a = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(normal, a)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(normal, e1)])


def _up_camera(capture: RGBDCapture) -> np.ndarray | None:
    """The camera-frame direction of the world's +z when the capture has a pose
    (``T_world_camera`` not the identity), else None: up is unknown."""
    T = capture.T_world_camera
    if np.allclose(T, np.eye(4)):
        return None
    return T[:3, :3].T @ np.array([0.0, 0.0, 1.0])


def _ransac_plane(points: np.ndarray, distance: float, rng: np.random.Generator,
                  iterations: int = 500, batch: int = 50) -> tuple[np.ndarray, float] | None:
    """The plane (unit normal, offset) with the most points within ``distance``, by RANSAC
    (3-point samples from ``rng``: deterministic, where Open3D's parallel RANSAC is not),
    refined by a least-squares fit to its inliers."""
    best, best_count = None, 0
    p32 = points.astype(np.float32)
    for start in range(0, iterations, batch):
        k = min(batch, iterations - start)
        idx = rng.integers(0, len(points), size=(k, 3))
        a, b, c = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n, axis=1)
        ok = norm > 1e-12
        if not ok.any():
            continue
        n, a = n[ok] / norm[ok, None], a[ok]
        d = -np.einsum("ij,ij->i", n, a)
        counts = (np.abs(p32 @ n.T.astype(np.float32) + d.astype(np.float32)) <= distance
                  ).sum(axis=0)
        i = int(np.argmax(counts))
        if counts[i] > best_count:
            best, best_count = (n[i], float(d[i])), int(counts[i])
    if best is None:
        return None
    n, d = best
    inl = points[np.abs(points @ n + d) <= distance]
    if len(inl) >= 3:  # refine: the least-squares plane of the inliers
        centre = inl.mean(axis=0)
        _, _, vt = np.linalg.svd(inl - centre, full_matrices=False)
        n = vt[-1] if np.dot(vt[-1], best[0]) >= 0 else -vt[-1]
        d = -float(n @ centre)
    return n, d


def find_support_plane(capture: RGBDCapture, pts: np.ndarray, flat: np.ndarray,
                       params: ObjectParams) -> SupportPlane | None:
    """The support plane of the capture's points (module docstring, step 1): of the (up to
    ``max_planes``) largest planes that each hold ``min_plane_fraction`` of the points, the
    one whose normal is nearest to up when the capture's pose says where up is
    (:func:`_up_camera`: a table, not the wall behind it), else the largest."""
    if len(pts) < 3:
        return None
    distance = max(params.plane_distance_min_m,
                   params.plane_distance_rel * float(np.median(pts[:, 2])))
    _, centres = _voxel_ids(pts, params.voxel_m)
    if len(centres) > params.max_points:
        rng = np.random.default_rng(params.seed)
        centres = centres[rng.choice(len(centres), params.max_points, replace=False)]
    planes: list[tuple[np.ndarray, float, np.ndarray]] = []
    rest = centres
    rng = np.random.default_rng(params.seed)
    for _ in range(params.max_planes):
        if len(rest) < 3:
            break
        fit = _ransac_plane(rest, distance, rng)
        if fit is None:
            break
        n, d = fit
        if d < 0:  # the camera (the origin) on the positive side: n·0 + d > 0
            n, d = -n, -d
        inliers = np.abs(pts @ n + d) <= distance
        if inliers.mean() < params.min_plane_fraction:
            break
        planes.append((n, d, inliers))
        rest = rest[np.abs(rest @ n + d) > distance]
    if not planes:
        return None
    up = _up_camera(capture)
    n, d, inliers = planes[0] if up is None else max(planes, key=lambda p: float(p[0] @ up))
    mask = np.zeros(capture.height * capture.width, dtype=bool)
    mask[flat[inliers]] = True
    h = pts[inliers] @ n + d
    noise = 1.4826 * float(np.median(np.abs(h - np.median(h))))
    return SupportPlane(n, d, mask.reshape(capture.height, capture.width), distance, noise)
