"""The support plane: of the planes RANSAC finds in the capture's cloud, the one objects
stand on (step 1 of :mod:`gaafdex_core.objects`)."""

from __future__ import annotations

import cv2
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


#: how near (pixels) an object's foot is to the plane's inliers to stand on them
FOOT_PX = 4
#: the share of an object's foot that may have points below the plane near it
THROUGH_FRACTION = 0.2


def _depth_edges(capture: RGBDCapture, edge_rel: float) -> np.ndarray:
    """H×W bool: pixels without depth, or whose right or lower neighbour's depth differs by
    more than ``edge_rel`` × depth (both pixels of such a pair)."""
    z = np.where(capture.valid_depth, capture.depth_m, np.nan).astype(np.float32)
    edge = ~np.isfinite(z)
    with np.errstate(invalid="ignore"):
        for dv, du in ((0, 1), (1, 0)):
            za, zb = z[: z.shape[0] - dv, : z.shape[1] - du], z[dv:, du:]
            jump = ~(np.abs(za - zb) <= edge_rel * np.fmax(za, zb))
            edge[: z.shape[0] - dv, : z.shape[1] - du] |= jump
            edge[dv:, du:] |= jump
    return edge


def standing_pixels(capture: RGBDCapture, pts: np.ndarray, flat: np.ndarray, normal: np.ndarray,
                    d: float, distance: float, edges: np.ndarray, params: ObjectParams) -> int:
    """How many pixels belong to objects that stand on the plane (n, d): connected pieces
    of the points above it (cut at depth edges), each at least ``min_pixels``, at most
    ``max_height_m`` high, whose foot (its pixels within ``contact_m`` of the plane's inlier
    band) meets the plane in the image (within ``FOOT_PX`` of its inliers) and does not go
    on below it (at most ``THROUGH_FRACTION`` of the foot's points have a point below the
    plane within twice the inlier distance plus ``contact_m``). A desk's leg rises from the
    floor to the desk's top and stands on nothing; cut by a chair's seat, it goes on below
    the seat; a bottle stands on the desk."""
    h = pts @ normal + d
    H, W = capture.height, capture.width
    flat_height = np.full(H * W, np.nan)
    flat_height[flat] = h
    height = flat_height.reshape(H, W)
    above = (height > distance) & ~edges
    count, labels, stats, _ = cv2.connectedComponentsWithStats(above.astype(np.uint8),
                                                               connectivity=4)
    if count <= 1:
        return 0
    high = np.full(count, -np.inf)
    np.maximum.at(high, labels[above], height[above])
    near = np.ones((2 * FOOT_PX + 1, 2 * FOOT_PX + 1), np.uint8)
    with np.errstate(invalid="ignore"):
        on = cv2.dilate((np.abs(height) <= distance).astype(np.uint8), near) > 0
        foot = above & (height <= distance + params.contact_m)
    ok = ((np.bincount(labels[foot & on], minlength=count) > 0)
          & (high <= params.max_height_m) & (stats[:, cv2.CC_STAT_AREA] >= params.min_pixels))
    ok[0] = False
    reach = 2 * distance + params.contact_m  # across the inlier band, and a little more
    under = pts[(h < -distance) & (h >= -distance - reach)]
    if ok.any() and len(under):
        from scipy.spatial import cKDTree

        tree = cKDTree(under)
        lookup = np.full(H * W, -1, dtype=np.int64)
        lookup[flat] = np.arange(len(flat))
        for i in np.flatnonzero(ok):
            feet = pts[lookup[np.flatnonzero(foot & (labels == i))]]
            gap, _ = tree.query(feet, distance_upper_bound=reach)
            ok[i] = float(np.isfinite(gap).mean()) <= THROUGH_FRACTION
    return int(stats[ok, cv2.CC_STAT_AREA].sum())


def _cuts(points: np.ndarray, n: np.ndarray, d: float, distance: float) -> bool:
    """Whether the plane (n, d) cuts through a larger plane's inlier ``points``: more than
    5 % of them on each side (a plane through a mug's side crosses the table under it; a
    desk lies wholly above the floor, a wall wholly behind the table)."""
    h = points @ n + d
    return min(float((h > distance).mean()), float((h < -distance).mean())) > 0.05


def _choose_by_standing(capture: RGBDCapture, pts: np.ndarray, flat: np.ndarray,
                        planes: list[tuple[np.ndarray, float, np.ndarray]], distance: float,
                        up: np.ndarray | None, params: ObjectParams) -> int | None:
    """The index of the plane the most object pixels stand on (:func:`standing_pixels`), of
    the planes facing up when the pose tells up (within 30°) that do not cut through a
    larger plane (:func:`_cuts`); None when no object stands on any. (A box's top that a can
    stands on loses to the table, on which the box and its can stand as one piece.)"""
    edges = _depth_edges(capture, params.edge_rel)
    best, best_score = None, 0
    for i, (n, d, inl) in enumerate(planes):
        if up is not None and float(n @ up) < np.cos(np.radians(30.0)):
            continue
        if any(_cuts(pts[other[2]], n, d, distance)
               for j, other in enumerate(planes) if j != i and other[2].sum() > inl.sum()):
            continue
        score = standing_pixels(capture, pts, flat, n, d, distance, edges, params)
        if score > best_score:
            best, best_score = i, score
    return best


def find_support_plane(capture: RGBDCapture, pts: np.ndarray, flat: np.ndarray,
                       params: ObjectParams) -> SupportPlane | None:
    """The support plane of the capture's points (module docstring, step 1). RANSAC finds
    up to ``max_planes`` planes, the largest first: the first must hold
    ``min_plane_fraction`` of the points, each later one ``min_support_fraction`` with
    ``support="standing"`` (the default: the plane most object pixels stand on, a small desk
    and not the floor around it) or ``min_plane_fraction`` with ``support="largest"``. With
    ``largest``, or when no object stands on any plane, the one whose normal is nearest to
    up when the capture's pose says where up is (:func:`_up_camera`: a table, not the wall
    behind it), else the largest."""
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
    later = (params.min_support_fraction if params.support == "standing"
             else params.min_plane_fraction)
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
        if inliers.mean() < (later if planes else params.min_plane_fraction):
            break
        planes.append((n, d, inliers))
        rest = rest[np.abs(rest @ n + d) > distance]
    if not planes:
        return None
    up = _up_camera(capture)
    chosen = None
    if params.support == "standing" and len(planes) > 1:
        chosen = _choose_by_standing(capture, pts, flat, planes, distance, up, params)
    if chosen is None:  # of the planes holding min_plane_fraction
        large = [i for i, p in enumerate(planes) if p[2].mean() >= params.min_plane_fraction]
        chosen = 0 if up is None else max(large, key=lambda i: float(planes[i][0] @ up))
    n, d, inliers = planes[chosen]
    mask = np.zeros(capture.height * capture.width, dtype=bool)
    mask[flat[inliers]] = True
    h = pts[inliers] @ n + d
    noise = 1.4826 * float(np.median(np.abs(h - np.median(h))))
    return SupportPlane(n, d, mask.reshape(capture.height, capture.width), distance, noise)
