"""Where the hand goes in an exocentric image: our Inspire hand in the task's gesture, its
functional fingertip on a point of the tool's functional region, turned by the orientation
rule, pushed out of the tool and the table (at most :data:`MAX_PENETRATION_M` deep)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gaafdex_core.data.synth.shapes import Tool
from gaafdex_core.geometry import pose, transform_point, transform_points
from gaafdex_core.hand.gestures import get_gesture
from gaafdex_core.hand.model import InspireHand, load_hand
from gaafdex_core.hand.surface import hand_parts
from gaafdex_core.hand.wrist import hand_orientation_from_surface
from gaafdex_core.meshes import surface_samples
from gaafdex_core.taxonomy import gesture_for

#: how deep a sample point of the hand may lie inside the tool or the table (m)
MAX_PENETRATION_M = 0.002


@dataclass
class HandPlacement:
    """A gesture placed on a tool: the hand pose, its contact and how well it fits."""

    gesture_id: int
    finger: str
    joints: dict[str, float]
    T_world_hand: np.ndarray
    contact_world: np.ndarray
    normal_world: np.ndarray
    penetration_m: float  # deepest hand sample point inside the tool or table
    standoff_m: float  # how far the hand was pushed out along the normal


def hand_contact_points(hand: InspireHand, joints: dict[str, float], *, count: int = 3000
                        ) -> np.ndarray:
    """Points on the hand's surface, hand frame: every mesh vertex and ``count`` more spread
    over the surface by area (so a flat palm face is covered too).
    """
    parts = hand_parts(hand, joints)
    return np.concatenate([*(p.vertices for p in parts), surface_samples(parts, count)])


def _surface_sample(tool: Tool, task: str, rng: np.random.Generator
                    ) -> tuple[np.ndarray, np.ndarray]:
    """A point on the task's functional region (tool frame) and the outward normal there."""
    reg = tool.regions[task]
    part = tool.parts[tool.part_index(reg.part)]
    n0 = reg.normal
    t1 = np.cross(n0, [0.3, 0.5, 0.8])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n0, t1)
    off = rng.normal(size=2)
    off *= 0.35 * reg.radius * np.sqrt(rng.uniform()) / (np.linalg.norm(off) + 1e-12)
    p = reg.anchor + off[0] * t1 + off[1] * t2
    eps = 1e-5
    for _ in range(4):  # Newton steps onto the part's surface
        d = part.sdf(p[None])[0]
        g = np.array([(part.sdf((p + eps * e)[None])[0] - part.sdf((p - eps * e)[None])[0])
                      / (2 * eps) for e in np.eye(3)])
        g /= np.linalg.norm(g)
        p = p - d * g
    return p, g


def _random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """n×3×3 rotations, uniform over SO(3) (from uniform unit quaternions)."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], axis=1)


def place_hand(tool: Tool, task: str, T_world_tool: np.ndarray, rng: np.random.Generator,
               hand: InspireHand | None = None, *, random_candidates: int = 200,
               attempts: int = 6, max_standoff_m: float = 0.008) -> HandPlacement:
    """Pose the task's gesture so its functional fingertip touches the functional region.

    The fingertip is pinned on a point of the region; orientations are searched (24 with the
    fingertip's pressing direction along the inward normal, turned about it, and
    ``random_candidates`` uniform ones), scoring how deep the hand enters the tool or the
    table beyond :data:`MAX_PENETRATION_M` first and how far the pressing direction is from
    the inward normal second. The best is pushed out along the normal until no sample point
    of the hand is deeper than :data:`MAX_PENETRATION_M`; a new contact point is drawn (up to
    ``attempts`` times) while that needs more than ``max_standoff_m``.
    """
    hand = hand or load_hand()
    gid = gesture_for(task, tool.name)
    assert gid is not None, f"{task} {tool.name} is not an FAH pair"
    joints = get_gesture(gid).joints
    finger = tool.regions[task].finger
    pts_hand = hand_contact_points(hand, joints)
    coarse = pts_hand[:: max(1, len(pts_hand) // 900)]
    tip = hand.link_poses(joints)[f"R_{finger}_tip"][:3, 3]
    press = hand.closing_direction(joints, finger)
    T_tool_world = np.linalg.inv(T_world_tool)

    def penetration(R: np.ndarray, t: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """Deepest penetration per candidate: R K×3×3, t K×3 → K."""
        pw = np.einsum("kij,nj->kni", R, pts) + t[:, None, :]
        pt = transform_points(T_tool_world, pw)
        inside = tool.penetration(pt.reshape(-1, 3)).reshape(len(R), -1).max(axis=1)
        return np.maximum(inside, np.maximum(0.0, -pw[..., 2].min(axis=1)))

    best: HandPlacement | None = None
    for _ in range(attempts):
        p_tool, n_tool = _surface_sample(tool, task, rng)
        contact, normal = transform_point(T_world_tool, p_tool), T_world_tool[:3, :3] @ n_tool
        t1 = np.cross(normal, [0.3, 0.5, 0.8])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(normal, t1)
        rolls = rng.uniform(0, 2 * np.pi) + np.linspace(0, 2 * np.pi, 24, endpoint=False)
        aligned = np.stack([hand_orientation_from_surface(
            hand, joints, finger, normal, np.cos(a) * t1 + np.sin(a) * t2) for a in rolls])
        R = np.concatenate([aligned, _random_rotations(rng, random_candidates)])
        t = contact[None] - np.einsum("kij,j->ki", R, tip)
        pen = penetration(R, t, coarse)
        misalign = 1.0 + np.einsum("kij,j->ki", R, press) @ normal  # 0 when pressing inward
        k = int(np.argmin(200.0 * np.maximum(pen - MAX_PENETRATION_M, 0.0) + misalign))
        Rk, tk = R[k], t[k].copy()
        depth = float(penetration(Rk[None], tk[None], pts_hand)[0])
        standoff = 0.0
        for _ in range(10):
            if depth <= MAX_PENETRATION_M:
                break
            step = depth - 0.5 * MAX_PENETRATION_M
            tk += normal * step
            standoff += step
            depth = float(penetration(Rk[None], tk[None], pts_hand)[0])
        T = pose(Rk, tk)
        placed = HandPlacement(gid, finger, dict(joints), T, contact, normal, depth, standoff)
        if best is None or placed.standoff_m < best.standoff_m:
            best = placed
        if standoff <= max_standoff_m and depth <= MAX_PENETRATION_M:
            break
    assert best is not None
    return best


# ---------------------------------------------------------------------------- samples
