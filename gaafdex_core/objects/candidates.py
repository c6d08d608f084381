"""Object candidates on the support plane: DBSCAN, image components, their cuts and joins
(steps 2–3 of :mod:`gaafdex_core.objects`)."""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.errors import InputError
from gaafdex_core.objects.plane import (
    _pixel_points,
    _plane_basis,
    _voxel_ids,
    find_support_plane,
)
from gaafdex_core.objects.scene import (
    DEFAULT_PARAMS,
    ObjectCandidate,
    ObjectParams,
    SceneObjects,
    SupportPlane,
    mask_box,
)


def _dbscan_labels(pts: np.ndarray, params: ObjectParams) -> np.ndarray:
    """Per point: its DBSCAN cluster (−1 noise), clustered on voxel representatives."""
    import open3d as o3d

    inverse, centres = _voxel_ids(pts, params.voxel_m)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(centres))
    labels = np.asarray(pcd.cluster_dbscan(eps=params.eps_m, min_points=params.min_points))
    return labels[inverse]


def _normals(capture: RGBDCapture, z: np.ndarray, scale: int, origin: tuple[int, int] = (0, 0)
             ) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points and unit normals (towards the camera; NaN without depth) of depth
    ``z`` — the capture's window whose top-left pixel is ``origin`` (u, v) — from central
    differences ``scale`` pixels apart of the box-filtered point map."""
    K = capture.intrinsics
    H, W = z.shape
    valid = np.isfinite(z).astype(np.float32)
    zz = np.nan_to_num(z, nan=0.0).astype(np.float32)
    k = (2 * scale + 1, 2 * scale + 1)
    wsum = cv2.boxFilter(valid, -1, k, normalize=False)
    zs = cv2.boxFilter(zz, -1, k, normalize=False) / np.maximum(wsum, 1e-6)
    zs[~np.isfinite(z)] = np.nan
    u, v = np.meshgrid(np.arange(W, dtype=np.float32) + origin[0],
                       np.arange(H, dtype=np.float32) + origin[1])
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
    more than ``crease_deg``), where one object meets another or the table. Computed on the
    window of ``object_px``'s box (with a margin wider than the normals' reach): the same
    labels as on the whole image, at the cost of the object's size."""
    out = np.full(object_px.shape, -1, dtype=np.int32)
    vs, us = np.nonzero(object_px)
    if len(vs) == 0:
        return out
    s = params.normal_scale_px
    margin = 2 * s + 2
    v0, u0 = max(int(vs.min()) - margin, 0), max(int(us.min()) - margin, 0)
    v1 = min(int(vs.max()) + margin + 1, object_px.shape[0])
    u1 = min(int(us.max()) + margin + 1, object_px.shape[1])
    window = object_px[v0:v1, u0:u1]
    z = np.where(window, capture.depth_m[v0:v1, u0:u1], np.float32(np.nan)).astype(np.float32)
    out[v0:v1, u0:u1] = _window_labels(*_normals(capture, z, s, (u0, v0)), window, params)
    return out


def _window_labels(P: np.ndarray, n: np.ndarray, object_px: np.ndarray, params: ObjectParams
                   ) -> np.ndarray:
    """:func:`_component_labels` on a window's points ``P`` and normals ``n``."""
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
    return _grow((lab + 1).astype(np.uint16), object_px, 2 * s + 1).astype(np.int32) - 1


def _grow(lab: np.ndarray, into: np.ndarray, steps: int | None = None) -> np.ndarray:
    """``lab`` (uint16, 0: none) grown a pixel a step over the pixels of ``into`` it does
    not label, each to the label that reaches it first (of two at once, the larger); at most
    ``steps`` steps, else until no more is reached."""
    lab = lab.copy()
    free = into & (lab == 0)
    kernel = np.ones((3, 3), np.uint8)
    step = 0
    while free.any() and (steps is None or step < steps):
        reach = cv2.dilate(lab, kernel)
        new = free & (reach > 0)
        if not new.any():
            break
        lab[new] = reach[new]
        free &= ~new
        step += 1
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


def find_objects(capture: RGBDCapture, params: ObjectParams = DEFAULT_PARAMS) -> SceneObjects:
    """The support plane and the object candidates of a capture (module docstring)."""
    flat, pts = _pixel_points(capture)
    if len(pts) == 0:
        raise InputError(capture.depth_source or capture.source, "depth",
                         "valid depth to find objects in", "no valid pixel")
    plane = find_support_plane(capture, pts, flat, params)
    H, W = capture.height, capture.width
    low_px = np.zeros((H, W), dtype=bool)  # lower than the inlier distance, above the noise
    if plane is not None:
        h = plane.height(pts)
        keep = (h > object_height(plane, params)) & (h <= params.max_height_m)
        inliers = np.abs(h) <= plane.distance_m
        basis = _plane_basis(plane.normal)
        plane_uv = pts[inliers] @ basis.T
        keep[keep] = _footprint(pts[keep] @ basis.T, plane_uv, 2 * params.voxel_m)
        if params.object_sigmas:
            low = keep & (h <= plane.distance_m)
            low_px.flat[flat[low]] = True
            keep &= ~low
    else:
        keep = np.ones(len(pts), dtype=bool)
    obj_flat, obj_pts = flat[keep], pts[keep]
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

    if params.method == "hybrid":  # every cluster (or one too large for a tool) split at
        split = []                 # edges, and joined again where the cut was within one
        for m in parts:
            if not params.cut_every_cluster and size_of(m) <= params.max_object_m:
                split.append(m)
                continue
            split += _fill(_rejoin(_component_labels(capture, m, params), size_of, params), m)
        parts = split
    parts = [m for m in parts if int(m.sum()) >= params.min_pixels
             and solidity(m, capture.valid_depth) >= params.min_solidity]
    if low_px.any():
        parts += _flat_objects(parts, low_px, capture, size_of, params)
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
        objects.append(ObjectCandidate(i, mask_box(closed), closed, centre, extent,
                                       int(m_valid.sum())))
    return SceneObjects(plane, objects, params)


def object_height(plane: SupportPlane, params: ObjectParams) -> float:
    """The height above the plane from which a point is of an object: the plane's inlier
    distance, or with ``object_sigmas`` that many times the plane's measured noise (at least
    ``plane_distance_min_m``), so that a knife or scissors lying flat, lower than the inlier
    distance, stand out of the table."""
    if not params.object_sigmas:
        return plane.distance_m
    return max(params.plane_distance_min_m, params.object_sigmas * plane.noise_m)


def _flat_objects(parts: list[np.ndarray], low_px: np.ndarray, capture: RGBDCapture,
                  size_of: Callable[[np.ndarray], float], params: ObjectParams
                  ) -> list[np.ndarray]:
    """The objects lying flat (a knife, scissors): among the pixels lower than the plane's
    inlier distance but above its noise (``low_px``, with ``object_sigmas``) and the
    candidates', cut at depth jumps and concave creases (:func:`_component_labels`: where
    one object meets another or the table), each piece that holds no candidate's pixel, is
    solid and fits one tool. The low pixels of a piece that holds a candidate (its foot)
    stay out of it; with ``join_low_parts``, where the piece holds one candidate and reaches
    out of it by more than a foot's band (a mallet's handle lying flat beside its head), the
    candidate takes the piece's low pixels, if it still fits one tool (``parts`` changed)."""
    taller = np.zeros(low_px.shape, dtype=bool)
    for m in parts:
        taller |= m
    pieces = _component_labels(capture, low_px | taller, params)
    held = np.unique(pieces[taller & (pieces >= 0)])
    if params.join_low_parts:
        band = np.ones((11, 11), np.uint8)  # a foot's band: 5 px around the candidate
        for piece in held:
            m = pieces == piece
            inside = [k for k, part in enumerate(parts) if (part & m).any()]
            low = m & low_px & ~taller
            if len(inside) != 1 or not low.any():
                continue
            k = inside[0]
            far = low & ~(cv2.dilate(parts[k].astype(np.uint8), band) > 0)
            joined = parts[k] | low
            if (int(far.sum()) >= params.min_pixels // 2
                    and size_of(joined) <= params.max_object_m):
                parts[k] = joined
    out = []
    for piece in np.unique(pieces[pieces >= 0]):
        m = pieces == piece
        if (piece not in held and int(m.sum()) >= params.min_pixels
                and solidity(m, capture.valid_depth) >= params.min_solidity
                and size_of(m) <= params.max_object_m):
            out.append(m)
    return out


def _fill(pieces: list[np.ndarray], cluster: np.ndarray) -> list[np.ndarray]:
    """The pieces of a cut cluster grown over the cluster's pixels that the cut left out (its
    edges, parts too small to keep), each pixel to the piece it is reached from first; one
    piece, or none, is the whole cluster."""
    if len(pieces) <= 1:
        return [cluster]
    lab = np.zeros(cluster.shape, np.uint16)
    for i, m in enumerate(pieces):
        lab[m] = i + 1
    lab = _grow(lab, cluster)
    return [lab == i + 1 for i in range(len(pieces))]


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
