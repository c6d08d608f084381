"""Objects in a capture: the support surface found in the depth, the object candidates on it,
and the square crops around them that the model sees.

1. The capture's valid depth is back-projected; the support plane is the largest plane that
   RANSAC finds in a voxel-downsampled copy of the cloud (our own, seeded: Open3D's
   ``segment_plane`` runs in parallel and is not repeatable)
   (inlier distance ``plane_distance_rel`` × the median depth, at least
   ``plane_distance_min_m``: a RealSense D435's depth noise grows with depth). It is kept
   only when it holds ``min_plane_fraction`` of the points; of up to ``max_planes`` such
   planes, the one whose normal is nearest to up when the capture's pose tells up (a table,
   not the wall behind it), else the largest.
2. Object points are those above the plane by more than the inlier distance and at most
   ``max_height_m``, whose foot on the plane falls inside the plane's own footprint (the
   convex hull of its inliers, on a grid in the plane: a tabletop's objects stand on it;
   walls and people behind the table's edge do not). With no support plane, every point is
   a candidate point.
3. Candidates, by ``method``: ``dbscan`` (Open3D's DBSCAN on the object points
   voxel-downsampled at ``voxel_m``, ``eps_m`` apart, every pixel then taking its voxel's
   label); ``components`` (connected components of the object pixels in the image, cut where
   neighbouring depths jump by more than ``edge_rel`` × depth or the surface folds inwards
   by more than ``crease_deg``, a concave crease where one object meets another);
   ``hybrid`` (the default): DBSCAN, and a cluster wider than ``max_object_m`` (more than
   one hand-held tool: objects that touch) cut into components and neighbouring parts
   joined again, the most compact join first, while the join fits ``max_object_m``
   (:func:`_rejoin`: a cut through one object is undone). Parts under ``min_pixels``
   are noise, and so are parts whose pixels are mostly isolated (under ``min_solidity`` of
   them with at least 5 of their 8 neighbours in the part or without depth,
   :func:`solidity`: a wall at the table's back edge has its feet on the footprint's
   border, and its depth noise scatters a random part of its pixels onto the table, which
   DBSCAN can gather into one cluster); a part lying mostly (``contained_fraction``)
   inside a larger one's box is merged into it, and so are two parts whose tops are one
   circle at one height (an open container's wall and its inside, :func:`_merge_rims`);
   candidates wider than ``max_candidate_m`` (a wall, a shelf) are dropped.
   Each candidate's mask is closed over the depth holes inside it (a sensor's holes on
   shiny or dark surfaces).

Failure modes (docs/objects.md): objects that touch, in 3-D, closer than ``eps_m`` become one
candidate (a mug against a bottle); thin objects lying flat (a knife, a cable) are within the
plane's inlier distance and are not found; an object larger than the table's visible part
is cut at the footprint.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import cv2
import numpy as np

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.errors import InputError

METHODS = ("hybrid", "dbscan", "components")
#: How much of an object's size its crop adds on each side (:func:`crop_box`).
CROP_MARGIN = 0.15
#: The crops' width : height (:func:`crop_box`): square. 4 / 3 (the training images' 640 ×
#: 480, squashed to the square input as an object in such a crop would be) measured worse on
#: synthetic scenes (``benchmarks/crops.py``, docs/objects.md).
CROP_ASPECT = 1.0


@dataclass(frozen=True)
class ObjectParams:
    """Settings of :func:`find_objects` (see the module docstring)."""

    method: str = "hybrid"
    voxel_m: float = 0.004
    plane_distance_rel: float = 0.02
    plane_distance_min_m: float = 0.004
    min_plane_fraction: float = 0.15
    max_planes: int = 3
    max_height_m: float = 0.4
    eps_m: float = 0.012
    min_points: int = 8
    min_pixels: int = 200
    min_solidity: float = 0.8
    edge_rel: float = 0.01
    crease_deg: float = 25.0
    normal_scale_px: int = 3
    max_object_m: float = 0.3
    max_candidate_m: float = 0.6
    contained_fraction: float = 0.6
    max_points: int = 200_000  # the plane fit's sample after downsampling
    seed: int = 0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InputError(None, "method", f"one of {', '.join(METHODS)}", self.method)
        for name in ("voxel_m", "plane_distance_rel", "plane_distance_min_m", "max_height_m",
                     "eps_m", "edge_rel", "crease_deg", "min_solidity"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise InputError(None, name, "a positive number", value)
        for name in ("min_points", "min_pixels", "max_points", "normal_scale_px", "max_planes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise InputError(None, name, "a positive integer", value)


@dataclass(frozen=True, eq=False)
class SupportPlane:
    """The support surface: unit ``normal`` (camera frame, towards the camera) and offset
    ``d`` (n·p + d = 0 on the plane), its inlier pixels and the inlier distance used."""

    normal: np.ndarray
    d: float
    mask: np.ndarray  # H×W bool
    distance_m: float

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed height of camera-frame points above the plane (positive towards the
        camera)."""
        return points @ self.normal + self.d


@dataclass(frozen=True, eq=False)
class ObjectCandidate:
    """One object on the support surface: ``box`` (u0, v0, u1, v1) in pixels, end exclusive;
    ``mask`` H×W bool; ``centre`` and ``extent`` of its 3-D points (camera frame, metres; the
    extent along the plane's two in-plane principal axes and its height above the plane, or
    its own principal axes when there is no plane); ``n_points`` valid-depth pixels."""

    id: int
    box: tuple[int, int, int, int]
    mask: np.ndarray
    centre: np.ndarray
    extent: np.ndarray
    n_points: int

    @property
    def pixel_area(self) -> int:
        """Pixels in the mask."""
        return int(self.mask.sum())

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready summary (the mask as its pixel count; :func:`objects_json` adds
        nothing more, the mask is an image)."""
        return {"id": self.id, "box": list(self.box), "pixel_area": self.pixel_area,
                "n_points": self.n_points, "centre": [float(x) for x in self.centre],
                "extent": [float(x) for x in self.extent]}


@dataclass(frozen=True, eq=False)
class SceneObjects:
    """A capture's support plane (None when none was found) and object candidates, ids 0…n−1
    by decreasing pixel area."""

    plane: SupportPlane | None
    objects: list[ObjectCandidate]
    params: ObjectParams = field(default_factory=ObjectParams)

    def get(self, object_id: int, *, source: str | None = None) -> ObjectCandidate:
        """The candidate with this id, else an :class:`InputError` listing the ids."""
        for obj in self.objects:
            if obj.id == object_id:
                return obj
        ids = ", ".join(str(o.id) for o in self.objects) or "none: no object was found"
        raise InputError(source, "object", f"a candidate id ({ids})", object_id)

    def holding_most(self, heat: np.ndarray) -> ObjectCandidate | None:
        """The candidate whose mask holds most of an H×W heatmap (on a synthetic scene, with
        its GT: the tool, as an operator would choose it), None when none holds any (the
        first of equals)."""
        mass = [float(heat[o.mask].sum()) for o in self.objects]
        if not mass or max(mass) <= 0:
            return None
        return self.objects[int(np.argmax(mass))]

    def at_pixel(self, u: int, v: int) -> ObjectCandidate | None:
        """The candidate whose mask holds pixel (u, v), if any."""
        for obj in self.objects:
            h, w = obj.mask.shape
            if 0 <= v < h and 0 <= u < w and obj.mask[v, u]:
                return obj
        return None

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready summary."""
        plane = None if self.plane is None else {
            "normal": [float(x) for x in self.plane.normal], "d": float(self.plane.d),
            "inlier_pixels": int(self.plane.mask.sum()),
            "distance_m": float(self.plane.distance_m)}
        return {"plane": plane, "objects": [o.to_json() for o in self.objects],
                "params": asdict(self.params)}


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
    return SupportPlane(n, d, mask.reshape(capture.height, capture.width), distance)


def _dbscan_labels(pts: np.ndarray, params: ObjectParams) -> np.ndarray:
    """Per point: its DBSCAN cluster (−1 noise), clustered on voxel representatives."""
    import open3d as o3d

    inverse, centres = _voxel_ids(pts, params.voxel_m)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(centres))
    labels = np.asarray(pcd.cluster_dbscan(eps=params.eps_m, min_points=params.min_points))
    return labels[inverse]


def _normals(capture: RGBDCapture, z: np.ndarray, scale: int
             ) -> tuple[np.ndarray, np.ndarray]:
    """H×W×3 camera-frame points and unit normals (towards the camera; NaN without depth)
    of depth ``z`` from central differences ``scale`` pixels apart of the box-filtered
    point map."""
    K = capture.intrinsics
    H, W = capture.height, capture.width
    valid = np.isfinite(z).astype(np.float32)
    zz = np.nan_to_num(z, nan=0.0).astype(np.float32)
    k = (2 * scale + 1, 2 * scale + 1)
    wsum = cv2.boxFilter(valid, -1, k, normalize=False)
    zs = cv2.boxFilter(zz, -1, k, normalize=False) / np.maximum(wsum, 1e-6)
    zs[~np.isfinite(z)] = np.nan
    u, v = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    P = np.stack([(u - K.cx) / K.fx * zs, (v - K.cy) / K.fy * zs, zs], axis=-1)
    du = np.full_like(P, np.nan)
    dv = np.full_like(P, np.nan)
    du[:, scale:-scale] = P[:, 2 * scale:] - P[:, : -2 * scale]
    dv[scale:-scale] = P[2 * scale:] - P[: -2 * scale]
    n = np.cross(du, dv)
    n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-12
    n = np.where((n[..., 2:3] > 0), -n, n)  # towards the camera: n·p < 0
    return P, n


def _component_labels(capture: RGBDCapture, object_px: np.ndarray, params: ObjectParams
                      ) -> np.ndarray:
    """H×W int32 labels (−1 none): connected components of ``object_px`` split at depth
    jumps (more than ``edge_rel`` × depth between neighbours) and at concave creases (the
    surface normals of neighbours ``normal_scale_px`` apart turning towards each other by
    more than ``crease_deg``), where one object meets another or the table."""
    z = np.where(object_px, capture.depth_m, np.float32(np.nan)).astype(np.float32)
    P, n = _normals(capture, z, params.normal_scale_px)
    z = P[..., 2]
    H, W = z.shape
    edge = ~np.isfinite(z)
    cos_max = np.cos(np.radians(params.crease_deg))
    s = params.normal_scale_px
    for dv, du in ((0, s), (s, 0)):
        pa, pb = P[: H - dv, : W - du], P[dv:, du:]
        na, nb = n[: H - dv, : W - du], n[dv:, du:]
        za, zb = pa[..., 2], pb[..., 2]
        with np.errstate(invalid="ignore"):
            jump = np.abs(za - zb) > params.edge_rel * np.maximum(za, zb)
            concave = (np.einsum("...i,...i", nb - na, pb - pa) < 0) & (
                np.einsum("...i,...i", na, nb) < cos_max)
        cut = np.nan_to_num(jump | concave, nan=False).astype(bool)
        edge[: H - dv, : W - du] |= cut
        edge[dv:, du:] |= cut
    fg = (object_px & ~edge).astype(np.uint8)
    count, lab = cv2.connectedComponents(fg, connectivity=4)
    lab = lab.astype(np.int32) - 1  # background → −1
    sizes = np.bincount(lab[lab >= 0].ravel(), minlength=max(count - 1, 0))
    small = np.flatnonzero(sizes < params.min_pixels)
    lab[np.isin(lab, small)] = -1
    # the edge pixels of the objects take a neighbouring component's label
    for _ in range(2 * s + 1):
        rest = object_px & (lab < 0)
        if not rest.any():
            break
        grown = cv2.dilate((lab + 1).astype(np.uint16), np.ones((3, 3), np.uint8))
        lab[rest] = grown[rest].astype(np.int32) - 1
    return lab


def solidity(mask: np.ndarray, valid_depth: np.ndarray) -> float:
    """The fraction of a mask's pixels with at least 5 of their 8 neighbours in the mask or
    without depth: about 1 for a surface seen whole (the sensor's holes in it and all), about
    0.6 for scattered speckle in front of another surface."""
    if not mask.any():
        return 0.0
    near = (mask | ~valid_depth).astype(np.uint8)
    neighbours = cv2.filter2D(near, -1, np.ones((3, 3), np.float32),
                              borderType=cv2.BORDER_CONSTANT) - near
    return float(((neighbours >= 5) & mask).sum() / mask.sum())


def _close_mask(mask: np.ndarray, capture: RGBDCapture) -> np.ndarray:
    """``mask`` with the depth holes it encloses filled (and small gaps closed): only
    pixels without depth are added, never another surface's."""
    k = max(3, round(0.01 * max(mask.shape)) | 1)
    closed = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE,
                              cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))) > 0
    holes = ~capture.valid_depth
    filled = mask | (closed & holes)
    # holes fully enclosed by the object: flood the outside and take what it cannot reach
    inv = (~filled).astype(np.uint8)
    _, lab = cv2.connectedComponents(inv, connectivity=4)
    border = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
    enclosed = (inv > 0) & ~np.isin(lab, border)
    return filled | (enclosed & holes)


def objects_or_none(capture: RGBDCapture) -> SceneObjects:
    """:func:`find_objects`, or no candidates where the capture has no valid depth (the
    whole image is then worked on)."""
    try:
        return find_objects(capture)
    except InputError:
        return SceneObjects(None, [])


def find_objects(capture: RGBDCapture, params: ObjectParams = ObjectParams()) -> SceneObjects:
    """The support plane and the object candidates of a capture (module docstring)."""
    flat, pts = _pixel_points(capture)
    if len(pts) == 0:
        raise InputError(capture.depth_source or capture.source, "depth",
                         "valid depth to find objects in", "no valid pixel")
    plane = find_support_plane(capture, pts, flat, params)
    if plane is not None:
        h = plane.height(pts)
        keep = (h > plane.distance_m) & (h <= params.max_height_m)
        inliers = np.abs(h) <= plane.distance_m
        basis = _plane_basis(plane.normal)
        plane_uv = pts[inliers] @ basis.T
        keep[keep] = _footprint(pts[keep] @ basis.T, plane_uv, 2 * params.voxel_m)
    else:
        keep = np.ones(len(pts), dtype=bool)
    obj_flat, obj_pts = flat[keep], pts[keep]
    H, W = capture.height, capture.width
    labels = np.full(H * W, -1, dtype=np.int32)
    if len(obj_pts):
        if params.method in ("dbscan", "hybrid"):
            labels[obj_flat] = _dbscan_labels(obj_pts, params)
        else:
            px = np.zeros(H * W, dtype=bool)
            px[obj_flat] = True
            labels = _component_labels(capture, px.reshape(H, W), params).ravel()
    labels_img = labels.reshape(H, W)
    lookup = np.full(H * W, -1, dtype=np.int64)
    lookup[flat] = np.arange(len(flat))
    parts = [labels_img == lab for lab in np.unique(labels_img[labels_img >= 0])]

    def size_of(m: np.ndarray) -> float:  # a part's longest side along the plane
        return float(max(_centre_extent(pts[lookup[np.flatnonzero(m & capture.valid_depth)]],
                                        plane)[1][:2]))

    if params.method == "hybrid":  # a cluster too large for one tool: split at edges
        split = []
        for m in parts:
            if size_of(m) <= params.max_object_m:
                split.append(m)
                continue
            split += _rejoin(_component_labels(capture, m, params), size_of, params)
        parts = split
    parts = [m for m in parts if int(m.sum()) >= params.min_pixels
             and solidity(m, capture.valid_depth) >= params.min_solidity]
    parts = _merge_contained(parts, pts, lookup, plane, capture, params)
    if plane is not None:
        parts = _merge_rims(parts, pts, lookup, plane, capture, params)
    parts = [m for m in parts if max(_centre_extent(
        pts[lookup[np.flatnonzero(m & capture.valid_depth)]], plane)[1]) <= params.max_candidate_m]
    parts.sort(key=lambda m: -int(m.sum()))
    objects = []
    for i, m in enumerate(parts):
        m_valid = m & capture.valid_depth
        p = pts[lookup[np.flatnonzero(m_valid)]]
        centre, extent = _centre_extent(p, plane)
        closed = _close_mask(m, capture)
        vs, us = np.nonzero(closed)
        box = (int(us.min()), int(vs.min()), int(us.max()) + 1, int(vs.max()) + 1)
        objects.append(ObjectCandidate(i, box, closed, centre, extent, int(m_valid.sum())))
    return SceneObjects(plane, objects, params)


def _rejoin(sub: np.ndarray, size_of: Callable[[np.ndarray], float], params: ObjectParams
            ) -> list[np.ndarray]:
    """The parts of a cut cluster (``sub``: H×W labels, −1 none), neighbours joined again
    while the joined part still fits one tool (``size_of`` at most ``max_object_m``), the
    most compact join first: the edges that cut one object from another are kept, those
    within one object (a drill's grip meeting its battery at a crease) are undone."""
    groups = {int(lab): sub == lab for lab in np.unique(sub[sub >= 0])}
    pairs: set[tuple[int, int]] = set()
    for a, b in ((sub[:, :-1], sub[:, 1:]), (sub[:-1], sub[1:])):
        touch = (a >= 0) & (b >= 0) & (a != b)
        pairs |= {(int(min(x, y)), int(max(x, y))) for x, y in zip(a[touch], b[touch],
                                                                     strict=True)}
    joined = {(i, j): size_of(groups[i] | groups[j]) for i, j in pairs}  # each join's size
    while joined:
        (i, j), size = min(joined.items(), key=lambda kv: (kv[1], kv[0]))
        if size > params.max_object_m:
            break
        groups[i] |= groups.pop(j)  # j's neighbours become i's; only i's joins change size
        nbrs = {x for pair in joined if i in pair or j in pair for x in pair} - {i, j}
        joined = {p: v for p, v in joined.items() if i not in p and j not in p}
        joined |= {(min(i, x), max(i, x)): size_of(groups[i] | groups[x]) for x in nbrs}
    return list(groups.values())


def _merge_into_larger(parts: list[np.ndarray], accepts: Callable[[int, int], bool]
                       ) -> list[np.ndarray]:
    """Merge each part, the smallest first, into the first larger one (a lower index: the
    parts are sorted by decreasing size) for which ``accepts(larger, smaller)``."""
    merged = [False] * len(parts)
    for j in range(len(parts) - 1, 0, -1):
        for i in range(j):
            if not merged[i] and accepts(i, j):
                parts[i] = parts[i] | parts[j]
                merged[j] = True
                break
    return [m for m, gone in zip(parts, merged, strict=True) if not gone]


def _merge_contained(parts: list[np.ndarray], pts: np.ndarray, lookup: np.ndarray,
                     plane: SupportPlane | None, capture: RGBDCapture,
                     params: ObjectParams) -> list[np.ndarray]:
    """Merge each part whose points lie mostly (``contained_fraction``) inside a larger
    part's box (its extent grown by ``eps_m``) into that part: the inside of a mug or a
    bowl, seen past its rim, is of the mug."""
    parts = sorted(parts, key=lambda m: -int(m.sum()))
    points = [pts[lookup[np.flatnonzero(m & capture.valid_depth)]] for m in parts]
    frames = [_box_frame(p, plane) for p in points]

    def inside(i: int, j: int) -> bool:
        axes, lo, hi = frames[i]
        c = points[j] @ axes.T
        return bool(np.all((c >= lo - params.eps_m) & (c <= hi + params.eps_m), axis=1).mean()
                    >= params.contained_fraction)

    return _merge_into_larger(parts, inside)


def _circle(xy: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The least-squares circle through 2-D points (Kåsa's algebraic fit): centre, radius
    and the RMS of the points' distances from it."""
    a = np.c_[xy, np.ones(len(xy))]
    (d, e, f), *_ = np.linalg.lstsq(a, -(xy ** 2).sum(1), rcond=None)
    centre = -np.array([d, e]) / 2
    radius = float(np.sqrt(max(centre @ centre - f, 0.0)))
    return centre, radius, float(np.sqrt(np.mean((np.linalg.norm(xy - centre, axis=1)
                                                  - radius) ** 2)))


def _merge_rims(parts: list[np.ndarray], pts: np.ndarray, lookup: np.ndarray,
                plane: SupportPlane, capture: RGBDCapture, params: ObjectParams
                ) -> list[np.ndarray]:
    """Merge two parts that are one open container seen past its rim (a bowl's outer wall
    and its inside; a mug's body and its inner back wall, which a depth edge and the
    sensor's shadow along the rim cut apart): their tops are at one height (within the
    plane's inlier distance), the points of both tops lie on one circle in the plane
    (RMS within ``voxel_m``, the cloud's resolution; radius at most half of
    ``max_object_m``), and the smaller part lies inside that circle (within ``eps_m``)."""
    basis = _plane_basis(plane.normal)
    tol = plane.distance_m
    uv, tops, rims = [], [], []
    for m in parts:
        p = pts[lookup[np.flatnonzero(m & capture.valid_depth)]]
        h = plane.height(p)
        top = float(np.percentile(h, 98)) if len(h) else 0.0
        uv.append(p @ basis.T)
        tops.append(top)
        rims.append(uv[-1][h >= top - tol])

    def one_rim(i: int, j: int) -> bool:
        if abs(tops[i] - tops[j]) > tol or len(rims[i]) < 3 or len(rims[j]) < 3:
            return False
        centre, radius, rms = _circle(np.concatenate([rims[i], rims[j]]))
        if rms > params.voxel_m or radius > params.max_object_m / 2:
            return False
        return bool(np.percentile(np.linalg.norm(uv[j] - centre, axis=1), 99)
                    <= radius + params.eps_m)

    return _merge_into_larger(parts, one_rim)


def _box_frame(p: np.ndarray, plane: SupportPlane | None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The axes (rows) of :func:`_centre_extent` and the points' low and high coordinates
    along them."""
    axes = _axes(p, plane)
    c = p @ axes.T
    return axes, c.min(0), c.max(0)


def _footprint(uv: np.ndarray, plane_uv: np.ndarray, cell: float) -> np.ndarray:
    """Whether each 2-D point (plane coordinates) lies inside the convex hull of
    ``plane_uv``, rasterised on a grid of ``cell`` metres."""
    lo = plane_uv.min(0)
    grid = np.floor((plane_uv - lo) / cell).astype(np.int32)
    size = grid.max(0) + 1
    raster = np.zeros((int(size[1]), int(size[0])), dtype=np.uint8)
    hull = cv2.convexHull(grid.reshape(-1, 1, 2))
    cv2.fillConvexPoly(raster, hull, 1)
    g = np.floor((uv - lo) / cell).astype(np.int64)
    ok = (g[:, 0] >= 0) & (g[:, 0] < size[0]) & (g[:, 1] >= 0) & (g[:, 1] < size[1])
    out = np.zeros(len(uv), dtype=bool)
    out[ok] = raster[g[ok, 1], g[ok, 0]] > 0
    return out


def _axes(p: np.ndarray, plane: SupportPlane | None) -> np.ndarray:
    """Three unit axes (rows) for points: the in-plane principal axes and the plane's
    normal, or the points' own principal axes."""
    mean = p.mean(0)
    if plane is not None:
        basis = _plane_basis(plane.normal)
        uv = (p - mean) @ basis.T
        _, _, vt = np.linalg.svd(uv - uv.mean(0), full_matrices=False)
        return np.vstack([vt @ basis, plane.normal[None]])
    _, _, axes = np.linalg.svd(p - mean, full_matrices=False)
    return axes


def _centre_extent(p: np.ndarray, plane: SupportPlane | None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Centre (the middle of the extent) and extent of points along :func:`_axes`."""
    axes = _axes(p, plane)
    coords = p @ axes.T
    lo, hi = coords.min(0), coords.max(0)
    return ((lo + hi) / 2) @ axes, hi - lo


@dataclass(frozen=True)
class Target:
    """What the model is run on: the whole image (``box`` None), or an object's ``box``
    (u0, v0, u1, v1, end exclusive) and ``mask`` (H×W bool; the box when there is no mask),
    with the candidate's ``object_id`` when it is one."""

    box: tuple[int, int, int, int] | None = None
    mask: np.ndarray | None = None
    object_id: int | None = None

    @classmethod
    def of(cls, obj: ObjectCandidate) -> Target:
        """The target of an object candidate."""
        return cls(obj.box, obj.mask, obj.id)

    @classmethod
    def from_box(cls, box: Any, capture: RGBDCapture, *, source: str | None = "--box"
                 ) -> Target:
        """A target from a user's box, checked against the image."""
        try:
            u0, v0, u1, v1 = (int(x) for x in box)
        except (TypeError, ValueError):
            raise InputError(None, source, "four integers U0 V0 U1 V1", box) from None
        if not (0 <= u0 < u1 <= capture.width and 0 <= v0 < v1 <= capture.height):
            raise InputError(None, source, f"0 ≤ U0 < U1 ≤ {capture.width} and 0 ≤ V0 < V1 ≤ "
                             f"{capture.height} (pixels, end exclusive)", [u0, v0, u1, v1])
        mask = np.zeros((capture.height, capture.width), dtype=bool)
        mask[v0:v1, u0:u1] = True
        return cls((u0, v0, u1, v1), mask)

    def to_json(self) -> dict[str, Any] | None:
        """The proposal's ``object`` field (None for the whole image)."""
        if self.box is None:
            return None
        return {"id": self.object_id, "box": [int(x) for x in self.box]}


def render_objects(capture: RGBDCapture, scene: SceneObjects) -> np.ndarray:
    """The capture's image with the support plane tinted and each candidate's mask, box and
    id drawn (H×W×3 uint8 RGB)."""
    img = capture.color.astype(np.float32)
    if scene.plane is not None:
        img[scene.plane.mask] = 0.6 * img[scene.plane.mask] + 0.4 * np.array([60, 60, 200])
    rng = np.random.default_rng(1)
    colours = rng.integers(64, 256, size=(max(1, len(scene.objects)), 3))
    for obj, c in zip(scene.objects, colours, strict=False):
        img[obj.mask] = 0.5 * img[obj.mask] + 0.5 * c
    out = np.clip(img, 0, 255).astype(np.uint8)
    scale = max(1, round(max(out.shape[:2]) / 640))
    for obj, c in zip(scene.objects, colours, strict=False):
        col = tuple(int(x) for x in c)
        u0, v0, u1, v1 = obj.box
        cv2.rectangle(out, (u0, v0), (u1 - 1, v1 - 1), col, 2 * scale)
        cv2.putText(out, str(obj.id), (u0 + 3 * scale, v0 + 18 * scale),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.6 * scale, (255, 255, 255), 3 * scale)
        cv2.putText(out, str(obj.id), (u0 + 3 * scale, v0 + 18 * scale),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.6 * scale, col, scale)
    return out


# ---------------------------------------------------------------------------- crops


def crop_box(box: tuple[int, int, int, int], margin: float = CROP_MARGIN,
             aspect: float = CROP_ASPECT) -> tuple[int, int, int, int]:
    """The crop (u0, v0, u1, v1; it may reach outside the image) centred on a box, of width :
    height ``aspect``, the smallest that holds the box with ``margin`` of the box's larger
    side (in the crop's aspect) added on each side."""
    if not (np.isfinite(aspect) and aspect > 0):
        raise InputError(None, "aspect", "a positive width : height", aspect)
    if not (np.isfinite(margin) and margin >= 0):
        raise InputError(None, "margin", "a non-negative fraction of the box", margin)
    u0, v0, u1, v1 = box
    h = round(max(v1 - v0, (u1 - u0) / aspect) * (1 + 2 * margin))
    w = round(h * aspect)
    cu, cv = (u0 + u1) / 2, (v0 + v1) / 2
    a, b = round(cu - w / 2), round(cv - h / 2)
    return a, b, a + w, b + h


def crop_image(rgb: np.ndarray, crop: tuple[int, int, int, int]) -> np.ndarray:
    """The crop of an image; outside the image filled with the image's median colour."""
    u0, v0, u1, v1 = crop
    h, w = rgb.shape[:2]
    out = np.empty((v1 - v0, u1 - u0, 3), dtype=np.uint8)
    if u0 < 0 or v0 < 0 or u1 > w or v1 > h:  # the median only where it shows
        out[:] = np.median(rgb.reshape(-1, 3), axis=0).astype(np.uint8)
    a, b, c, d = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
    out[b - v0:d - v0, a - u0:c - u0] = rgb[b:d, a:c]
    return out


def crop_map(heat: np.ndarray, crop: tuple[int, int, int, int]) -> np.ndarray:
    """The crop of an H×W map; outside the map zero (:func:`crop_image` for maps)."""
    u0, v0, u1, v1 = crop
    h, w = heat.shape
    out = np.zeros((v1 - v0, u1 - u0), dtype=np.float32)
    a, b, c, d = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
    out[b - v0:d - v0, a - u0:c - u0] = heat[b:d, a:c]
    return out


def paste_map(crop_map: np.ndarray, crop: tuple[int, int, int, int], shape_hw: tuple[int, int]
              ) -> np.ndarray:
    """A map over a crop (any size) placed back into an H×W image of zeros."""
    u0, v0, u1, v1 = crop
    up = cv2.resize(crop_map.astype(np.float32), (u1 - u0, v1 - v0),
                    interpolation=cv2.INTER_LINEAR)
    h, w = shape_hw
    out = np.zeros((h, w), dtype=np.float32)
    a, b, c, d = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
    out[b:d, a:c] = up[b - v0:d - v0, a - u0:c - u0]
    return out


def masked_heat(heat: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The heat inside ``mask``, renormalised to a maximum of 1 (the unmasked heat when the
    mask holds none of it)."""
    out = np.where(mask, heat, 0.0).astype(np.float32)
    peak = float(out.max())
    return out / peak if peak > 0 else heat
