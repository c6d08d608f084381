"""Rendered samples of the synthetic data: exocentric (tool + posed hand), egocentric (tool
alone, with its GT heatmap) and RGB-D scenes, all on a table with a random camera and light.

World frame: the table top is the plane z = 0, z up. Cameras are OpenCV pinholes like a
RealSense D435's colour stream (640×480, fx ≈ 615). Every function takes a numpy
``Generator`` and is deterministic for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from gaafdex_core.capture import CameraIntrinsics, RGBDCapture
from gaafdex_core.data.synth.hand_placement import (
    HandPlacement,
    place_hand,
)
from gaafdex_core.data.synth.shapes import Part, Tool, rotation_rpy
from gaafdex_core.data.synth.tools import Scans, make_tool
from gaafdex_core.geometry import pose, project_points, transform_point, transform_points
from gaafdex_core.hand.landmarks import FINGER_LANDMARKS, hand_landmarks
from gaafdex_core.hand.model import InspireHand, load_hand
from gaafdex_core.hand.surface import hand_parts
from gaafdex_core.meshes import TEXTURES, MeshPart, Texture, primitive_mesh
from gaafdex_core.render import Render, look_at, render, render_hits

WIDTH, HEIGHT = 640, 480
TABLE_SIZE_M = 1.6


def d435_intrinsics(rng: np.random.Generator) -> CameraIntrinsics:
    """D435-like colour intrinsics with a little per-unit spread."""
    f = float(rng.uniform(608.0, 622.0))
    return CameraIntrinsics(WIDTH, HEIGHT, f, f * float(rng.uniform(0.998, 1.002)),
                            319.5 + float(rng.normal(0, 2)), 239.5 + float(rng.normal(0, 2)))


def table_mesh(rng: np.random.Generator) -> MeshPart:
    """A large table top (its upper face at z = 0) with a random finish."""
    v, f = primitive_mesh("box", (TABLE_SIZE_M, TABLE_SIZE_M, 0.04))
    hue_pick = rng.integers(3)
    base = [(0.55, 0.40, 0.27), (0.75, 0.75, 0.72), (0.25, 0.27, 0.30)][int(hue_pick)]
    rgb = tuple(float(np.clip(c * rng.uniform(0.8, 1.15), 0, 1)) for c in base)
    tex = Texture(str(rng.choice(["stripes", "speckle", "plain"])), float(rng.uniform(0.01,
                  0.05)), float(rng.uniform(0.05, 0.2)))
    return MeshPart("table", v, f, rgb, tex).transformed(pose(None, (0, 0, -0.02)))


def room_meshes(rng: np.random.Generator) -> list[MeshPart]:
    """A floor 0.75 m below the table top and four walls 1.6 m away, in random colours."""
    out = []
    v, f = primitive_mesh("box", (8.0, 8.0, 0.05))
    floor = tuple(float(c) for c in rng.uniform(0.2, 0.6, 3))
    out.append(MeshPart("floor", v, f, floor).transformed(pose(None, (0, 0, -0.775))))
    wall = tuple(float(c) for c in rng.uniform(0.5, 0.95, 3))
    v, f = primitive_mesh("box", (4.0, 0.05, 4.0))
    for k in range(4):
        R = rotation_rpy(0, 0, np.pi / 2 * k)
        shade = float(rng.uniform(0.85, 1.0))
        out.append(MeshPart("wall", v, f, tuple(c * shade for c in wall)).transformed(
            pose(R, R @ np.array([0.0, 1.6, 1.2]))))
    return out


def distractor_meshes(rng: np.random.Generator, keep_out: float, n: int) -> list[MeshPart]:
    """``n`` random primitives on the table, at least ``keep_out`` metres from the origin."""
    out = []
    for i in range(n):
        kind = str(rng.choice(["box", "cylinder", "sphere"]))
        s = float(rng.uniform(0.025, 0.06))
        ang, dist = rng.uniform(0, 2 * np.pi), keep_out + rng.uniform(0.03, 0.15)
        xy = (dist * np.cos(ang), dist * np.sin(ang))
        rgb = tuple(float(c) for c in rng.uniform(0.1, 0.95, 3))
        if kind == "box":
            size = (s, s * rng.uniform(0.6, 1.6), s * rng.uniform(0.5, 1.5))
            part = Part(f"distractor_{i}", "box", size,
                        pose(rotation_rpy(0, 0, rng.uniform(0, np.pi)), (*xy, size[2] / 2)),
                        rgb)
        elif kind == "cylinder":
            h = s * rng.uniform(0.8, 2.5)
            part = Part(f"distractor_{i}", "cylinder", (s / 2, h), pose(None, (*xy, h / 2)), rgb)
        else:
            part = Part(f"distractor_{i}", "sphere", (s / 2,), pose(None, (*xy, s / 2)), rgb)
        part.texture = str(rng.choice(["plain", "checker", "stripes"]))
        out.append(part.mesh())
    return out


CLUTTER_KINDS = ("tool", "box", "can", "fruit")


#: How the meshes that are not tools are named (the table, the room, the distractors and the
#: clutter's boxes, cans and fruit): every other mesh of a scene is part of a tool.
NOT_TOOLS = ("table", "floor", "wall", "distractor_", "clutter_")


def clutter_meshes(rng: np.random.Generator, tool_name: str, T_world_tool: np.ndarray,
                   centre_world: np.ndarray, radius: float, n: int) -> list[MeshPart]:
    """``n`` distractors around the tool, some touching it (their bounding spheres 0.85–1.3
    × the sum of the radii apart): other procedural tools, boxes, cans, fruit-like
    ellipsoids. Their parts carry no functional region: the GT stays on the tool."""
    from gaafdex_core.data.synth.tools import BUILDERS

    others = [name for name in BUILDERS if name != tool_name]
    out: list[MeshPart] = []
    for i in range(n):
        kind = str(rng.choice(CLUTTER_KINDS))
        yaw = rotation_rpy(0, 0, rng.uniform(0, 2 * np.pi))
        rgb = tuple(float(c) for c in rng.uniform(0.1, 0.95, 3))
        texture = str(rng.choice(TEXTURES))
        if kind == "tool":
            other = make_tool(str(rng.choice(others)), rng)
            c, r = other.bounding_radius()
            meshes = other.meshes(pose(yaw, (-c[0], -c[1], 0.0)))
        else:
            if kind == "box":
                size = tuple(float(x) for x in rng.uniform(0.03, 0.14, 3))
                part = Part(f"clutter_{i}", "box", size, pose(yaw, (0, 0, size[2] / 2)), rgb)
            elif kind == "can":
                rad, h = float(rng.uniform(0.025, 0.05)), float(rng.uniform(0.06, 0.16))
                part = Part(f"clutter_{i}", "cylinder", (rad, h), pose(None, (0, 0, h / 2)), rgb)
            else:  # a fruit: a sphere stretched along one axis
                rad = float(rng.uniform(0.025, 0.045))
                part = Part(f"clutter_{i}", "sphere", (rad,), pose(None, (0, 0, rad)), rgb)
            part.texture = texture
            mesh = part.mesh()
            if kind == "fruit":
                stretch = np.diag([float(rng.uniform(1.0, 2.2)), 1.0, 1.0, 1.0])
                mesh = mesh.transformed(pose(yaw) @ stretch)
            meshes = [mesh]
            v = np.concatenate([m.vertices for m in meshes])
            r = float(np.linalg.norm(v[:, :2] - v[:, :2].mean(0), axis=1).max())
        ang = rng.uniform(0, 2 * np.pi)
        dist = (radius + r) * float(rng.uniform(0.85, 1.3))
        xy = centre_world[:2] + dist * np.array([np.cos(ang), np.sin(ang)])
        T = pose(None, (float(xy[0]), float(xy[1]), 0.0))
        out += [m.transformed(T) for m in meshes]
    return out


def random_light(rng: np.random.Generator) -> np.ndarray:
    """A light direction (pointing from the light into the scene), from above."""
    az, el = rng.uniform(0, 2 * np.pi), rng.uniform(np.radians(35), np.radians(85))
    return -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def sample_camera(rng: np.random.Generator, intr: CameraIntrinsics, target: np.ndarray,
                  radius: float, *, facing: np.ndarray | None = None,
                  max_angle_deg: float = 60.0, fill: tuple[float, float] = (0.45, 0.7),
                  min_distance_m: float = 0.2) -> np.ndarray:
    """``T_world_camera`` looking at ``target`` from a random direction above the table.

    With ``facing`` (a unit vector), the viewing direction is within ``max_angle_deg`` of it;
    the distance makes a sphere of ``radius`` fill a fraction ``fill`` of the image height.
    """
    for _ in range(200):
        if facing is None:
            az, el = rng.uniform(0, 2 * np.pi), rng.uniform(np.radians(20), np.radians(70))
            d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        else:
            v = rng.normal(size=3)
            v /= np.linalg.norm(v)
            ang = np.radians(max_angle_deg) * np.sqrt(rng.uniform())
            t = v - np.dot(v, facing) * facing
            t /= np.linalg.norm(t)
            d = np.cos(ang) * facing + np.sin(ang) * t
        if d[2] > np.sin(np.radians(12)):  # above the table, not grazing it
            break
    else:
        d = np.array([0.0, -0.6, 0.8])
    half_fov = np.arctan(intr.height / 2 / intr.fy)
    frac = rng.uniform(*fill)
    dist = max(radius / np.sin(half_fov * frac), min_distance_m)
    eye = target + d / np.linalg.norm(d) * dist
    aim = target + rng.normal(0, 0.08 * radius, 3)
    return look_at(eye, aim, up=(0, 0, 1))


def realsense_depth(depth_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """D435-like depth: noise growing with z², 1 mm steps, holes along depth edges."""
    z = depth_m.astype(np.float64)
    valid = np.isfinite(z)
    filled = np.where(valid, z, 10.0).astype(np.float32)
    k = np.ones((5, 5), np.uint8)
    spread = cv2.dilate(filled, k) - cv2.erode(filled, k)
    edge = (spread > 0.02) & (rng.uniform(size=z.shape) < 0.7)
    dropout = rng.uniform(size=z.shape) < 0.004
    noisy = z + rng.normal(size=z.shape) * (0.0008 + 0.0025 * np.nan_to_num(z) ** 2)
    noisy = np.round(noisy * 1000) / 1000
    out = np.where(valid & ~edge & ~dropout & (noisy > 0.15) & (noisy < 4.0), noisy, np.nan)
    return out.astype(np.float32)


def place_tool(tool: Tool, rng: np.random.Generator) -> np.ndarray:
    """``T_world_tool``: the tool on the table near the origin, at a random yaw."""
    return pose(rotation_rpy(0, 0, rng.uniform(0, 2 * np.pi)),
                (rng.normal(0, 0.01), rng.normal(0, 0.01), 0.0))


def _region_world(tool: Tool, task: str, T_world_tool: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    r = tool.regions[task]
    return transform_point(T_world_tool, r.anchor), T_world_tool[:3, :3] @ r.normal


def _tool_render(tool: Tool, T_world_tool: np.ndarray, intr: CameraIntrinsics,
                 T_world_camera: np.ndarray, light: np.ndarray, extra: list[MeshPart],
                 look_rng: np.random.Generator | None = None) -> Render:
    """The tool and the rest; with ``look_rng``, in the real look
    (:mod:`gaafdex_core.data.synth.look`)."""
    if look_rng is None:
        return render(tool.meshes(T_world_tool) + extra, intr, T_world_camera,
                      light_dir_world=light, ambient=0.4)
    from gaafdex_core.data.synth import look

    meshes = (look.dress_tool(tool.meshes(T_world_tool), look_rng)
              + look.dress_surroundings(extra, look_rng))
    r = render(meshes, intr, T_world_camera, ambient=0.35, lights=look.lights(look_rng),
               shadows=True)
    r.color = look.camera_effects(r.color, look_rng)
    return r


def _look_rng(look: str, rng: np.random.Generator) -> np.random.Generator | None:
    """The real look's own random stream (one draw from ``rng``), None for the plain look
    (no draw: the images as before looks existed)."""
    from gaafdex_core.data.synth.look import check_look

    if check_look(look) == "plain":
        return None
    return np.random.default_rng(int(rng.integers(2**63)))


def region_projection(tool: Tool, task: str, T_world_tool: np.ndarray,
                      intr: CameraIntrinsics, T_world_camera: np.ndarray) -> np.ndarray:
    """H×W bool: the task's functional region projected into the view, whatever hides it."""
    part = tool.parts[tool.part_index(tool.regions[task].part)]
    hit_part, points = render_hits([part.mesh().transformed(T_world_tool)], intr,
                                   T_world_camera)
    return tool.region_mask(task, np.where(hit_part == 0, tool.part_index(part.name), -1),
                            points, T_world_tool)


@dataclass
class ExoSample:
    """An exocentric image: the tool with the posed hand, and its 21 landmarks (pixels)."""

    image: np.ndarray
    landmarks_px: np.ndarray  # 21×2
    landmarks_world: np.ndarray  # 21×3
    placement: HandPlacement
    region_mask: np.ndarray  # the functional region projected into the view (occluded or not)
    tool: Tool
    T_world_tool: np.ndarray
    T_world_camera: np.ndarray
    intrinsics: CameraIntrinsics
    hand_mask: np.ndarray  # H×W bool: the pixels where the hand is seen

    @property
    def hidden_region(self) -> float:
        """The share of the functional region's projection that the hand hides (what the
        exocentric image cannot show of the part; 0 when the region is out of view)."""
        area = int(self.region_mask.sum())
        return float((self.region_mask & self.hand_mask).sum() / area) if area else 0.0

    @property
    def functional_landmark(self) -> int:
        """Landmark id of the functional fingertip."""
        return FINGER_LANDMARKS[self.placement.finger][3]


def render_exo(tool_name: str, task: str, rng: np.random.Generator,
               hand: InspireHand | None = None, *, view_tries: int = 8,
               scans: Scans = None, look: str = "plain",
               max_hidden: float | None = None) -> ExoSample:
    """The tool with our Inspire hand in the task's gesture on its functional region.

    Like a photo of a person using a tool, the view shows the fingertip on the functional
    part: up to ``view_tries`` cameras are drawn until the functional fingertip landmark
    projects inside the functional region. With ``max_hidden`` (ours, default off: the
    views as before), drawing goes on until the hand's footprint also covers at most that
    share of the region's projection; the least covered of the fingertip's views is kept
    when none does.
    """
    hand = hand or load_hand()
    look_rng = _look_rng(look, rng)
    tool = make_tool(tool_name, rng, scans)
    T_wt = place_tool(tool, rng)
    placement = place_hand(tool, task, T_wt, rng, hand)
    intr = d435_intrinsics(rng)
    centre, radius = tool.bounding_radius()
    target = (transform_point(T_wt, centre) + placement.contact_world) / 2
    lm_world = hand_landmarks(hand, placement.joints, placement.T_world_hand)
    tip = FINGER_LANDMARKS[placement.finger][3]
    posed = hand_parts(hand, placement.joints, placement.T_world_hand)
    best: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
    for _ in range(view_tries):
        T_wc = sample_camera(rng, intr, target, radius * 1.5, facing=placement.normal_world,
                             max_angle_deg=50)
        T_cw = np.linalg.inv(T_wc)
        lm_px = project_points(transform_points(T_cw, lm_world), intr)
        mask = region_projection(tool, task, T_wt, intr, T_wc)
        u, v = np.round(lm_px[tip]).astype(int)
        if 0 <= u < intr.width and 0 <= v < intr.height and mask[v, u]:
            if max_hidden is None:
                break
            covered = (render_hits(posed, intr, T_wc)[0] >= 0) & mask
            hidden = float(covered.sum() / mask.sum())
            if best is None or hidden < best[0]:
                best = (hidden, T_wc, lm_px, mask)
            if hidden <= max_hidden:
                break
    if best is not None:
        _, T_wc, lm_px, mask = best
    light = random_light(rng)
    extra = [table_mesh(rng), *room_meshes(rng)]
    tint = rng.uniform(0.85, 1.05)
    hand_meshes = [MeshPart(m.name, m.vertices, m.triangles,
                            tuple(float(np.clip(c * tint, 0, 1)) for c in m.rgb))
                   for m in posed]
    r = _tool_render(tool, T_wt, intr, T_wc, light, extra + hand_meshes, look_rng)
    first_hand = len(tool.parts) + len(extra)  # the hand's meshes are rendered last
    return ExoSample(r.color, lm_px, lm_world, placement, mask, tool, T_wt, T_wc, intr,
                     r.part >= first_hand)


@dataclass
class EgoSample:
    """An egocentric image: the tool alone, with the functional-region mask and GT heatmap
    of each of its tasks.
    """

    image: np.ndarray
    depth_m: np.ndarray
    tool_mask: np.ndarray
    region_masks: dict[str, np.ndarray]
    heatmaps: dict[str, np.ndarray]  # float32 H×W in [0, 1]
    part: np.ndarray
    tool: Tool
    T_world_tool: np.ndarray
    T_world_camera: np.ndarray
    intrinsics: CameraIntrinsics
    clutter_tool_mask: np.ndarray  # H×W bool: the other tools among the clutter


def gt_heatmap(region_mask: np.ndarray, tool_mask: np.ndarray) -> np.ndarray:
    """The AGD20K-style GT heatmap of a region: its mask blurred, kept on the tool, max 1."""
    area = float(region_mask.sum())
    if area == 0:
        return np.zeros(region_mask.shape, np.float32)
    sigma = max(2.0, 0.35 * np.sqrt(area))
    heat = cv2.GaussianBlur(region_mask.astype(np.float32), (0, 0), sigma) * tool_mask
    return (heat / heat.max()).astype(np.float32)


def render_ego(tool_name: str, rng: np.random.Generator, *, task: str | None = None,
               distractors: int = 0, clutter: tuple[int, int] = (0, 0),
               min_region_px: int = 25, tries: int = 12,
               fill: tuple[float, float] = (0.45, 0.7), scans: Scans = None,
               look: str = "plain") -> EgoSample:
    """The tool on the table; with ``task``, the camera sees that functional region (at
    least ``min_region_px`` pixels of it). ``clutter`` (lo, hi): between lo and hi other
    objects around and touching it (:func:`clutter_meshes`; (0, 0) draws nothing, the
    generator's path before clutter). ``scans``: scanned tools (:func:`make_tool`);
    ``look``: plain or real (:mod:`gaafdex_core.data.synth.look`).
    """
    look_rng = _look_rng(look, rng)
    tool = make_tool(tool_name, rng, scans)
    T_wt = place_tool(tool, rng)
    centre, radius = tool.bounding_radius()
    target = transform_point(T_wt, centre)
    extra = [table_mesh(rng), *room_meshes(rng), *distractor_meshes(rng, radius, distractors)]
    if clutter[1] > 0:
        n = int(rng.integers(clutter[0], clutter[1] + 1))
        extra += clutter_meshes(rng, tool_name, T_wt, target, radius, n)
    light = random_light(rng)
    intr = d435_intrinsics(rng)
    for _ in range(tries):
        facing = None if task is None else _region_world(tool, task, T_wt)[1]
        T_wc = sample_camera(rng, intr, target, radius, facing=facing, max_angle_deg=55,
                             fill=fill, min_distance_m=0.2 if fill[1] > 0.5 else 0.35)
        r = _tool_render(tool, T_wt, intr, T_wc, light, extra, look_rng)
        tool_mask = (r.part >= 0) & (r.part < len(tool.parts))
        masks = {t: tool.region_mask(t, r.part, r.points_world, T_wt) for t in tool.regions}
        if task is None or masks[task].sum() >= min_region_px:
            break
    heat = {t: gt_heatmap(m, tool_mask) for t, m in masks.items()}
    clutter_tools = [len(tool.parts) + j for j, m in enumerate(extra)
                     if not m.name.startswith(NOT_TOOLS)]
    return EgoSample(r.color, r.depth_m, tool_mask, masks, heat, r.part, tool, T_wt, T_wc,
                     intr, np.isin(r.part, clutter_tools))


def render_scene(tool_name: str, tasks: tuple[str, ...], rng: np.random.Generator,
                 capture_id: str, *, clutter: tuple[int, int] = (0, 0), look: str = "plain",
                 scans: Scans = None) -> tuple[RGBDCapture, dict[str, np.ndarray]]:
    """An RGB-D capture of the tool among distractors (D435-like depth noise and holes), with
    the GT heatmap of each task; ``clutter``, ``look`` and ``scans`` as in
    :func:`render_ego` (the defaults draw the sample scenes).
    """
    capture, ego = render_scene_sample(tool_name, tasks, rng, capture_id, clutter=clutter,
                                       look=look, scans=scans)
    return capture, {t: ego.heatmaps[t] for t in tasks}


def render_scene_sample(tool_name: str, tasks: tuple[str, ...], rng: np.random.Generator,
                        capture_id: str, *, clutter: tuple[int, int] = (0, 0),
                        look: str = "plain", scans: Scans = None
                        ) -> tuple[RGBDCapture, EgoSample]:
    """:func:`render_scene`'s capture and the rendering it came from (the tool's mask)."""
    ego = render_ego(tool_name, rng, task=tasks[0], distractors=int(rng.integers(1, 4)),
                     fill=(0.28, 0.45), clutter=clutter, look=look, scans=scans)
    depth = realsense_depth(ego.depth_m, rng)
    capture = RGBDCapture(ego.image, depth, ego.intrinsics, ego.T_world_camera,
                          tool=tool_name, tasks=tasks, capture_id=capture_id)
    return capture, ego
