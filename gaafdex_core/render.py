"""A CPU renderer for triangle meshes (Open3D's RaycastingScene, Lambert + ambient shading),
and the one way this project draws a heatmap over colours (:func:`blend_heat`).

No GPU and no Vulkan: one ray per pixel through an OpenCV pinhole camera gives colour (per-part
albedo, shaded), depth in metres (NaN where nothing is hit) and a part-index mask. Also the
gesture contact sheet and a proposal drawn over its capture's image.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any, Literal, get_args

import numpy as np

from gaafdex_core.capture import CameraIntrinsics, RGBDCapture
from gaafdex_core.errors import InputError
from gaafdex_core.geometry import project_points, take_rows
from gaafdex_core.hand.model import InspireHand
from gaafdex_core.hand.surface import hand_parts
from gaafdex_core.meshes import MeshPart

if TYPE_CHECKING:
    from gaafdex_core.hand.gestures import Gesture
    from gaafdex_core.proposal import GraspProposal

#: How colours show a heatmap: the image's own colours, the heat blended over them, or the
#: heat alone.
ColorMode = Literal["rgb", "heat_over_rgb", "heat"]
COLOR_MODES: tuple[ColorMode, ...] = get_args(ColorMode)


def heat_colormap(values: np.ndarray) -> np.ndarray:
    """Heat values in [0, 1] (any shape) as uint8 RGB (OpenCV's JET: blue → red)."""
    import cv2

    v = np.round(np.clip(np.nan_to_num(values), 0, 1) * 255).astype(np.uint8)
    return cv2.applyColorMap(v.reshape(-1, 1), cv2.COLORMAP_JET)[:, 0, ::-1].reshape(
        (*np.shape(values), 3))


def blend_heat(rgb: np.ndarray, heat: np.ndarray, mode: ColorMode, opacity: float
               ) -> np.ndarray:
    """Colours (N×3 or H×W×3 uint8) in a colour mode of :data:`COLOR_MODES`; ``heat`` has
    the leading shape of ``rgb``. Over RGB, each colour mixes in the heat colour by
    ``opacity × heat`` so cold regions keep their own colour."""
    if mode not in COLOR_MODES:
        raise InputError(None, "colour mode", f"one of {', '.join(COLOR_MODES)}", mode)
    if mode == "rgb":
        return rgb
    hc = heat_colormap(heat).astype(np.float32)
    if mode == "heat":
        return hc.astype(np.uint8)
    a = (float(np.clip(opacity, 0, 1)) * np.clip(heat, 0, 1))[..., None]
    return np.round(rgb.astype(np.float32) * (1 - a) + hc * a).astype(np.uint8)


@dataclass
class Render:
    """What one render returns: ``color`` H×W×3 uint8, ``depth_m`` H×W float32 (NaN = miss),
    ``part`` H×W int32 (index into the parts, −1 = background), ``points_world`` H×W×3 hit
    points (NaN = miss).
    """

    color: np.ndarray
    depth_m: np.ndarray
    part: np.ndarray
    points_world: np.ndarray


def look_at(eye: Sequence[float] | np.ndarray, target: Sequence[float] | np.ndarray,
            up: Sequence[float] | np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """``T_world_camera`` of an OpenCV camera at ``eye`` looking at ``target`` (z forward,
    y down, with ``up`` pointing up in the image).
    """
    e, t, up_v = (np.asarray(x, dtype=np.float64) for x in (eye, target, up))
    z = t - e
    z /= np.linalg.norm(z)
    x = np.cross(z, up_v)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = e
    return T


def _unit_rays(intrinsics: CameraIntrinsics, window: tuple[int, int, int, int] | None = None
               ) -> np.ndarray:
    """h×w×3 unit ray directions in the camera frame through the pixel centres of
    ``window`` (u0, v0, u1, v1, end exclusive; default the whole image)."""
    u0, v0, u1, v1 = window or (0, 0, intrinsics.width, intrinsics.height)
    x = ((np.arange(u0, u1, dtype=np.float64) - intrinsics.cx) / intrinsics.fx)[None, :]
    y = ((np.arange(v0, v1, dtype=np.float64) - intrinsics.cy) / intrinsics.fy)[:, None]
    norm = np.sqrt(x * x + y * y + 1.0)  # as np.linalg.norm sums them: x², + y², + 1
    d = np.empty((*norm.shape, 3))
    np.divide(x, norm, out=d[..., 0])
    np.divide(y, norm, out=d[..., 1])
    np.divide(1.0, norm, out=d[..., 2])
    return d


@lru_cache(maxsize=8)
def _unit_rays_camera(intrinsics: CameraIntrinsics) -> np.ndarray:
    """:func:`_unit_rays` of the whole image (read-only, cached per intrinsics)."""
    d = _unit_rays(intrinsics)
    d.flags.writeable = False
    return d


def camera_rays(intrinsics: CameraIntrinsics, T_world_camera: np.ndarray,
                window: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """H×W×6 float32 rays (origin, unit direction) in the world frame, one per pixel centre
    (of ``window`` only, when given)."""
    d = _unit_rays_camera(intrinsics) if window is None else _unit_rays(intrinsics, window)
    rays = np.empty((*d.shape[:-1], 6), np.float32)
    rays[..., :3] = T_world_camera[:3, 3]
    rays[..., 3:] = d @ T_world_camera[:3, :3].T
    return rays


def _tensor(array: np.ndarray, dtype: type) -> Any:
    """An Open3D tensor holding a copy of ``array`` as ``dtype``."""
    import open3d as o3d

    return o3d.core.Tensor(np.ascontiguousarray(array, dtype))  # type: ignore[call-overload]


def _cast(parts: Sequence[MeshPart], intrinsics: CameraIntrinsics, T_world_camera: np.ndarray,
          window: tuple[int, int, int, int] | None = None
          ) -> tuple[np.ndarray, dict[str, Any]]:
    """The camera's rays (:func:`camera_rays`) and Open3D's first hits of them on ``parts``."""
    rays = camera_rays(intrinsics, T_world_camera, window)
    return rays, _scene(parts).cast_rays(_tensor(rays, np.float32))


def _scene(parts: Sequence[MeshPart]) -> Any:
    """An Open3D ``RaycastingScene`` of the parts (geometry id = index in ``parts``)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    for p in parts:
        scene.add_triangles(_tensor(p.vertices, np.float32), _tensor(p.triangles, np.uint32))
    return scene


def _footprint_window(parts: Sequence[MeshPart], intrinsics: CameraIntrinsics,
                      T_world_camera: np.ndarray) -> tuple[int, int, int, int] | None:
    """The pixels the parts' vertices project to, grown by 2 px and clipped to the image
    (None: the whole image, when a vertex is not in front of the camera)."""
    v = np.concatenate([p.vertices for p in parts])
    T_cw = np.linalg.inv(T_world_camera)
    pc = v @ T_cw[:3, :3].T + T_cw[:3, 3]
    if len(pc) == 0 or pc[:, 2].min() <= 1e-6:
        return None
    uv = project_points(pc, intrinsics)
    u0, v0 = np.floor(uv.min(0)).astype(int) - 2
    u1, v1 = np.ceil(uv.max(0)).astype(int) + 3
    u0, v0 = max(int(u0), 0), max(int(v0), 0)
    u1, v1 = min(int(u1), intrinsics.width), min(int(v1), intrinsics.height)
    return (u0, v0, max(u1, u0), max(v1, v0))


def render_hits(parts: Sequence[MeshPart], intrinsics: CameraIntrinsics,
                T_world_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What :func:`render` returns as ``part`` and ``points_world``, without shading, and
    casting only the rays through the parts' projected footprint: for masks, at a fraction
    of a render's cost."""
    H, W = intrinsics.height, intrinsics.width
    window = _footprint_window(parts, intrinsics, T_world_camera) or (0, 0, W, H)
    u0, v0, u1, v1 = window
    part = np.full((H, W), -1, dtype=np.int32)
    points = np.full((H, W, 3), np.nan, dtype=np.float32)
    if u1 <= u0 or v1 <= v0:
        return part, points
    rays, hits = _cast(parts, intrinsics, T_world_camera, window)
    t_hit = hits["t_hit"].numpy()
    hit = np.isfinite(t_hit)
    part[v0:v1, u0:u1] = np.where(hit, hits["geometry_ids"].numpy().astype(np.int64), -1)
    with np.errstate(invalid="ignore"):
        points[v0:v1, u0:u1] = np.where(
            hit[..., None], rays[..., :3] + rays[..., 3:] * t_hit[..., None], np.nan)
    return part, points


def render(parts: Sequence[MeshPart], intrinsics: CameraIntrinsics, T_world_camera: np.ndarray,
           *, light_dir_world: Sequence[float] | np.ndarray | None = None, ambient: float = 0.35,
           background: Sequence[int] = (255, 255, 255),
           lights: Sequence[tuple[np.ndarray, float]] | None = None,
           shadows: bool = False) -> Render:
    """Ray-cast ``parts`` (world frame) through the camera and shade them.

    Lambert shading with a directional light (default: from the camera, a little above) plus
    ``ambient``; both faces of a triangle are lit. With ``lights`` (directions from the light
    into the scene, and intensities) instead: ambient plus each light's Lambert term and
    each part's Blinn–Phong highlight (``MeshPart.specular``); with ``shadows`` the first
    (key) light is blocked where a shadow ray towards it hits the scene (parts named wall or
    floor cast and take none).
    """
    rays, hits = _cast(parts, intrinsics, T_world_camera)
    t_hit = hits["t_hit"].numpy()
    geom = hits["geometry_ids"].numpy().astype(np.int64)
    hit = np.isfinite(t_hit)
    part = np.where(hit, geom, -1).astype(np.int32)
    normal_world = hits["primitive_normals"].numpy()
    # depth along the optical axis, not along the ray
    z_dir = rays[..., 3:] @ T_world_camera[:3, 2]
    depth = np.where(hit, t_hit * z_dir, np.nan).astype(np.float32)
    if light_dir_world is None:
        light = T_world_camera[:3, :3] @ np.array([0.3, -0.6, -1.0])  # towards the light
    else:
        light = -np.asarray(light_dir_world, dtype=np.float64)
    light = light / np.linalg.norm(light)
    albedo = np.array([p.rgb for p in parts] + [(0.0, 0.0, 0.0)], dtype=np.float64)
    with np.errstate(invalid="ignore"):
        points = np.where(hit[..., None], rays[..., :3] + rays[..., 3:] * t_hit[..., None],
                          np.nan)
    highlight: np.ndarray | float = 0.0
    if lights is None:
        lambert = np.abs(normal_world @ light)
        shade = np.clip(ambient + (1.0 - ambient) * lambert, 0.0, 1.0)[..., None]
    else:
        shade, highlight = _lit(parts, geom, hit, points, normal_world, rays, lights,
                                ambient, shadows)
    # float64 colours, computed in place (each step the value the plain expression gives)
    rgb = albedo[np.where(hit, geom, len(parts))]
    rgb *= shade
    rgb *= 255.0
    pattern: np.ndarray | None = None  # the procedural textures' factors, one multiply
    for i, p in enumerate(parts):
        if p.image is None and (p.texture is None or p.texture.kind == "plain"):
            continue
        sel = np.flatnonzero(part == i)
        if not sel.size:
            continue
        if p.image is not None:  # a scanned mesh's image texture
            flat_rgb = rgb.reshape(-1, 3)
            flat_rgb[sel] *= p.texels(
                take_rows(hits["primitive_ids"].numpy(), sel).astype(np.int64),
                take_rows(hits["primitive_uvs"].numpy(), sel).astype(np.float64))
        if p.texture is not None and p.texture.kind != "plain":
            if pattern is None:
                pattern = np.ones(hit.shape)
            pattern.reshape(-1)[sel] = 1.0 - p.texture.strength * p.texture.pattern(
                take_rows(points, sel))
    if pattern is not None:
        rgb *= pattern[..., None]
    rgb += highlight * 255.0
    rgb[~hit] = np.asarray(background, dtype=np.float64)
    np.round(rgb, out=rgb)
    np.clip(rgb, 0, 255, out=rgb)
    return Render(rgb.astype(np.uint8), depth, part, points)


def _lit(parts: Sequence[MeshPart], geom: np.ndarray, hit: np.ndarray,
         points: np.ndarray, normal: np.ndarray, rays: np.ndarray,
         lights: Sequence[tuple[np.ndarray, float]], ambient: float, shadows: bool
         ) -> tuple[np.ndarray, np.ndarray]:
    """Shade (H×W×1) and specular highlight (H×W×1) under several lights (see render); with
    ``shadows`` the first (key) light casts them (:func:`_shadowed`), the fill lights do
    not. float32 over the whole image (a miss has a zero normal, so it takes no light):
    the shading is quantised to 8-bit colour anyway."""
    flat_rays = rays.reshape(-1, 6)
    view = -flat_rays[:, 3:]  # unit already (camera_rays)
    n = normal.reshape(-1, 3).copy()
    n[np.einsum("ij,ij->i", n, view) < 0] *= -1.0  # both faces lit: the one the ray meets
    g = np.where(hit, geom, len(parts)).reshape(-1)
    spec = np.array([p.specular for p in parts] + [(0.0, 1.0)], dtype=np.float32)
    ks, shininess = spec[g, 0], spec[g, 1]
    shiny = np.flatnonzero(ks > 0)
    # the room (walls, floor) casts no shadow, the lights being inside it, and takes none
    casts = [p.name not in ("wall", "floor") for p in parts]
    receives = np.array([*casts, False])[g]
    shade = np.full(len(g), ambient, dtype=np.float32)
    highlight = np.zeros(len(g), dtype=np.float32)
    for k, (direction, intensity) in enumerate(lights):
        to_light = -np.asarray(direction, np.float32)
        to_light /= np.linalg.norm(to_light)
        lam = np.clip(n @ to_light, 0.0, None)
        if shadows and k == 0 and any(casts):
            facing = np.flatnonzero((lam > 0) & receives)
            origin = take_rows(points, facing) + 1e-3 * take_rows(n, facing, lead=1)
            lam[facing[_shadowed(parts, casts, origin, to_light)]] = 0.0
        shade += np.float32(intensity) * lam
        if shiny.size:
            s = shiny[lam[shiny] > 0]
            half = view[s] + to_light
            half /= np.sqrt(np.einsum("ij,ij->i", half, half))[:, None] + 1e-12
            cos_h = np.clip(np.einsum("ij,ij->i", n[s], half), 0.0, 1.0)
            highlight[s] += np.float32(intensity) * ks[s] * cos_h ** shininess[s]
    shade = np.where(hit.reshape(-1), np.clip(shade, 0.0, 1.2), np.float32(ambient))
    return shade.reshape(*hit.shape, 1), highlight.reshape(*hit.shape, 1)


def _shadowed(parts: Sequence[MeshPart], casts: Sequence[bool], origin: np.ndarray,
              to_light: np.ndarray) -> np.ndarray:
    """Whether a ray from each origin (N×3) towards the light meets a part that ``casts``."""
    casters = _scene([p for p, c in zip(parts, casts, strict=True) if c])
    r = np.concatenate([origin, np.broadcast_to(to_light, origin.shape)], axis=1)
    return casters.test_occlusions(_tensor(r, np.float32)).numpy().astype(bool)


def gesture_contact_sheet(hand: InspireHand, gestures: Sequence[Gesture], *, tile: int = 240,
                          columns: int = 5) -> np.ndarray:
    """One image of every gesture (id, name, functional finger), each seen from two sides.

    ``gestures`` are :class:`gaafdex_core.hand.Gesture` values. Returns H×W×3 uint8 RGB.
    """
    import cv2

    intr = CameraIntrinsics(tile, tile, tile * 1.55, tile * 1.55, tile / 2, tile / 2)
    target = np.array([-0.03, -0.105, -0.005])
    views = [look_at(target + np.array([-0.34, 0.10, -0.20]), target, up=(0, -1, 0)),
             look_at(target + np.array([0.05, 0.16, -0.34]), target, up=(-1, 0, 0))]
    rows = (len(gestures) + columns - 1) // columns
    label_h = 34
    sheet = np.full((rows * (tile + label_h), columns * 2 * tile // 1, 3), 255, np.uint8)
    tip_rgb = {"thumb": (230, 51, 51), "index": (51, 191, 77), "middle": (51, 102, 230),
               "ring": (26, 204, 217), "pinky": (242, 191, 51)}
    for k, g in enumerate(gestures):
        r, c = divmod(k, columns)
        y0, x0 = r * (tile + label_h), c * 2 * tile
        parts = hand_parts(hand, g.joints)
        for j, view in enumerate(views):
            img = render(parts, intr, view, background=(246, 246, 248)).color
            sheet[y0 + label_h:y0 + label_h + tile, x0 + j * tile:x0 + (j + 1) * tile] = img
        cv2.rectangle(sheet, (x0, y0), (x0 + 2 * tile - 1, y0 + label_h + tile - 1),
                      (200, 200, 205), 1)
        cv2.putText(sheet, f"{g.id}: {g.name}", (x0 + 6, y0 + 15), cv2.FONT_HERSHEY_SIMPLEX,
                    0.45, (20, 20, 20), 1, cv2.LINE_AA)
        cv2.putText(sheet, f"functional: {g.functional_finger}", (x0 + 6, y0 + 30),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.4, tip_rgb[g.functional_finger], 1, cv2.LINE_AA)
    return sheet


def proposal_overlay(capture: RGBDCapture, heatmap: np.ndarray, proposal: GraspProposal,
                     hand: InspireHand,
                     *, alpha: float = 0.45) -> np.ndarray:
    """The capture's image with the heatmap, the contact and the posed hand drawn over it.

    The hand is rendered from the capture's camera and kept only where it is nearer than the
    measured depth, so the tool hides the parts of the hand behind it.
    """
    import cv2

    out = blend_heat(capture.color, heatmap, "heat_over_rgb", alpha).copy()
    g = proposal.grasp
    parts = hand_parts(hand, g.joints, np.asarray(g.T_world_hand))
    r = render(parts, capture.intrinsics, capture.T_world_camera)
    scene_depth = np.nan_to_num(capture.depth_m, nan=np.inf)
    visible = np.isfinite(r.depth_m) & (r.depth_m < scene_depth + 0.003)
    out[visible] = (0.25 * out[visible] + 0.75 * r.color[visible]).astype(np.uint8)
    u, v = g.contact_pixel
    cv2.circle(out, (int(u), int(v)), 6, (255, 255, 255), 2, cv2.LINE_AA)
    cv2.circle(out, (int(u), int(v)), 2, (255, 0, 255), -1, cv2.LINE_AA)
    return out
