"""The Inspire right hand: URDF loading, actuated → full joint mapping, forward kinematics.

The URDF is parsed with yourdfpy; forward kinematics is our own numpy walk down the joint
tree (a few microseconds per link), so that it can run inside post-processing and the app.
Joint values always travel as ``{joint name: radians}`` mappings.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from gaafdex_core.assets import urdf_dir
from gaafdex_core.errors import InputError
from gaafdex_core.geometry import axis_angle_matrix

ROOT_LINK = "R_hand_base_link"
FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")
ACTUATED_JOINTS: tuple[str, ...] = (
    "R_thumb_proximal_yaw_joint",
    "R_thumb_proximal_pitch_joint",
    "R_index_proximal_joint",
    "R_middle_proximal_joint",
    "R_ring_proximal_joint",
    "R_pinky_proximal_joint",
)
#: The actuated joint that closes each finger (the thumb closes with its pitch joint).
FINGER_JOINT: dict[str, str] = {
    "thumb": "R_thumb_proximal_pitch_joint",
    "index": "R_index_proximal_joint",
    "middle": "R_middle_proximal_joint",
    "ring": "R_ring_proximal_joint",
    "pinky": "R_pinky_proximal_joint",
}
TIP_LINKS: dict[str, str] = {finger: f"R_{finger}_tip" for finger in FINGERS}

DEFAULT_URDF = urdf_dir() / "inspire_hand_right.urdf"


@dataclass(frozen=True)
class Joint:
    """One URDF joint as FK needs it: its origin, axis, type, limits and mimic relation."""

    name: str
    parent: str
    child: str
    kind: str
    origin: np.ndarray  # 4×4, T_parent_joint
    axis: np.ndarray  # unit 3-vector in the joint frame
    lower: float
    upper: float
    mimic: tuple[str, float, float] | None  # (joint, multiplier, offset)


@dataclass(frozen=True)
class Visual:
    """One primitive visual shape of a link: ``kind`` box | cylinder | sphere | mesh."""

    link: str
    kind: str
    size: tuple[float, ...]  # box (x, y, z); cylinder (radius, length); sphere (radius,)
    origin: np.ndarray  # 4×4, T_link_shape
    rgba: tuple[float, ...]  # r, g, b, a in [0, 1]
    mesh_path: str | None = None


class InspireHand:
    """The hand's kinematic tree, read from a URDF with the Inspire joint and link names."""

    def __init__(self, urdf_path: str | Path = DEFAULT_URDF) -> None:
        import yourdfpy

        self.urdf_path = Path(urdf_path)
        path = self.urdf_path
        if not path.exists():
            raise InputError(path, None, "an existing URDF file", "no such file")
        from lxml import etree

        try:  # strictly first: yourdfpy logs a failed parse to stderr and retries leniently
            etree.parse(str(path), etree.XMLParser(remove_blank_text=True))
        except etree.XMLSyntaxError as err:
            raise InputError(path, f"line {err.lineno}", "well-formed XML", err.msg) from None
        except OSError as err:
            raise InputError(path, None, "a readable URDF file", str(err)) from None
        try:
            urdf = yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=False,
                                      load_collision_meshes=False)
        except Exception as err:  # yourdfpy/lxml raise many kinds on malformed XML
            raise InputError(path, None, "a well-formed URDF", f"{type(err).__name__}: {err}"
                             ) from None
        self.urdf = urdf
        joints: dict[str, Joint] = {}
        for name, j in urdf.joint_map.items():
            origin = np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=np.float64)
            axis = np.array([1.0, 0.0, 0.0]) if j.axis is None else np.asarray(j.axis, float)
            norm = np.linalg.norm(axis)
            if j.type != "fixed" and not norm > 0:
                raise InputError(path, f"joint {name}.axis", "a non-zero axis", axis.tolist())
            lower = upper = 0.0
            if j.limit is not None:
                lower = float(j.limit.lower if j.limit.lower is not None else 0.0)
                upper = float(j.limit.upper if j.limit.upper is not None else 0.0)
            mimic = None
            if j.mimic is not None:
                mimic = (j.mimic.joint, float(j.mimic.multiplier or 1.0),
                         float(j.mimic.offset or 0.0))
            joints[name] = Joint(name, j.parent, j.child, j.type, origin, axis / (norm or 1.0),
                                 lower, upper, mimic)
        for name in ACTUATED_JOINTS:
            if name not in joints:
                raise InputError(path, f"joint {name}", "the Inspire hand's 6 actuated joints "
                                 f"({', '.join(ACTUATED_JOINTS)})", "it is missing")
            if joints[name].mimic is not None or joints[name].kind != "revolute":
                raise InputError(path, f"joint {name}", "an actuated revolute joint",
                                 joints[name].kind + (" (mimic)" if joints[name].mimic else ""))
        links = set(urdf.link_map)
        for link in (ROOT_LINK, *TIP_LINKS.values()):
            if link not in links:
                raise InputError(path, f"link {link}", "the root and the 5 fingertip links",
                                 "it is missing")
        for j in joints.values():
            if j.mimic is not None and j.mimic[0] not in joints:
                raise InputError(path, f"joint {j.name}.mimic", "an existing joint", j.mimic[0])
        self.joints = joints
        # Parents before children, from the root.
        children: dict[str, list[Joint]] = {}
        for j in joints.values():
            children.setdefault(j.parent, []).append(j)
        order: list[Joint] = []
        stack = [ROOT_LINK]
        while stack:
            link = stack.pop()
            for j in children.get(link, []):
                order.append(j)
                stack.append(j.child)
        self._order = order
        self._poses: OrderedDict[tuple, dict[str, np.ndarray]] = OrderedDict()  # link_poses'
        reached = {ROOT_LINK} | {j.child for j in order}
        for link in (*TIP_LINKS.values(),):
            if link not in reached:
                raise InputError(path, f"link {link}", f"a link below {ROOT_LINK}",
                                 "it is not connected to the root")
        self.links = sorted(reached)

    # ------------------------------------------------------------------ joint values

    def limits(self, joint: str) -> tuple[float, float]:
        """(lower, upper) of a joint, radians."""
        j = self.joints[joint]
        return j.lower, j.upper

    def check_actuated(self, values: Mapping[str, float], *, source: str | None = None,
                       tolerance: float = 1e-6) -> dict[str, float]:
        """Validate a full set of 6 actuated joint values (names known, finite, within limits)."""
        unknown = set(values) - set(ACTUATED_JOINTS)
        if unknown:
            raise InputError(source, f"joint {sorted(unknown)[0]}",
                             f"one of the actuated joints {', '.join(ACTUATED_JOINTS)}",
                             sorted(unknown)[0])
        out: dict[str, float] = {}
        for name in ACTUATED_JOINTS:
            if name not in values:
                raise InputError(source, f"joint {name}", "a value for every actuated joint",
                                 "it is missing")
            try:
                if isinstance(values[name], (str, bytes, bool)):  # "0.5" is not a number
                    raise TypeError
                value = float(values[name])
            except (TypeError, ValueError):
                raise InputError(source, f"joint {name}", "a number (radians)",
                                 values[name]) from None
            lo, hi = self.limits(name)
            if not np.isfinite(value) or not lo - tolerance <= value <= hi + tolerance:
                raise InputError(source, f"joint {name}",
                                 f"a value within its limits {lo:g}…{hi:g} rad", value)
            out[name] = min(max(value, lo), hi)
        return out

    def full_configuration(self, actuated: Mapping[str, float]) -> dict[str, float]:
        """Every movable joint's value from the 6 actuated ones (mimic joints follow)."""
        q = self.check_actuated(actuated)
        full: dict[str, float] = {}
        for name, j in self.joints.items():
            if j.kind == "fixed":
                continue
            if j.mimic is not None:
                src, mult, off = j.mimic
                full[name] = mult * q.get(src, 0.0) + off
            else:
                full[name] = q.get(name, 0.0)
        return full

    # ------------------------------------------------------------------ kinematics

    def link_poses(self, actuated: Mapping[str, float]) -> dict[str, np.ndarray]:
        """``T_hand_link`` (4×4) of every link for the given actuated joint values (the
        last 64 configurations' poses are kept: a grasp search asks for the same ones again
        and again; each call gets its own copies)."""
        key = tuple(sorted((k, float(v)) for k, v in actuated.items()))
        cached = self._poses.get(key)
        if cached is None:
            cached = self._forward(actuated)
            self._poses[key] = cached
            if len(self._poses) > 64:
                self._poses.popitem(last=False)
        else:
            self._poses.move_to_end(key)
        return {k: v.copy() for k, v in cached.items()}

    def _forward(self, actuated: Mapping[str, float]) -> dict[str, np.ndarray]:
        """Forward kinematics: ``T_hand_link`` of every link, walking the joint tree."""
        full = self.full_configuration(actuated)
        poses = {ROOT_LINK: np.eye(4)}
        for j in self._order:
            T = poses[j.parent] @ j.origin
            if j.kind in ("revolute", "continuous"):
                M = np.eye(4)
                M[:3, :3] = axis_angle_matrix(j.axis, full[j.name])
                T = T @ M
            elif j.kind == "prismatic":
                M = np.eye(4)
                M[:3, 3] = j.axis * full[j.name]
                T = T @ M
            poses[j.child] = T
        return poses

    def tip_poses(self, actuated: Mapping[str, float]) -> dict[str, np.ndarray]:
        """``T_hand_tip`` (4×4) of each finger's tip frame, keyed by finger name."""
        poses = self.link_poses(actuated)
        return {finger: poses[link] for finger, link in TIP_LINKS.items()}

    def closing_direction(self, actuated: Mapping[str, float], finger: str,
                          step: float = 1e-3) -> np.ndarray:
        """Unit vector (hand frame) along which ``finger``'s tip moves as the finger closes.

        This is the direction in which the fingertip presses when the finger flexes, the
        approach direction used to place the fingertip against a surface.
        """
        joint = FINGER_JOINT[finger]
        lo, hi = self.limits(joint)
        q = self.check_actuated(actuated)
        a, b = dict(q), dict(q)
        a[joint] = max(lo, q[joint] - step)
        b[joint] = min(hi, q[joint] + step)
        link = TIP_LINKS[finger]
        d = self.link_poses(b)[link][:3, 3] - self.link_poses(a)[link][:3, 3]
        return d / np.linalg.norm(d)

    # ------------------------------------------------------------------ geometry

    def visuals(self) -> list[Visual]:
        """The URDF's visual shapes (primitives, or meshes by path) with their colours."""
        out: list[Visual] = []
        materials = {m.name: m for m in (self.urdf.robot.materials or []) if m.name}
        for link_name, link in self.urdf.link_map.items():
            for vis in link.visuals or []:
                geom = vis.geometry
                origin = np.eye(4) if vis.origin is None else np.asarray(vis.origin, float)
                rgba: tuple[float, ...] = (0.8, 0.8, 0.8, 1.0)
                mat = vis.material
                if mat is not None:
                    named = materials.get(mat.name) if mat.name else None
                    color = mat.color or (named.color if named is not None else None)
                    if color is not None and color.rgba is not None:
                        rgba = tuple(float(c) for c in color.rgba)
                if geom.box is not None:
                    out.append(Visual(link_name, "box", tuple(map(float, geom.box.size)),
                                      origin, rgba))
                elif geom.cylinder is not None:
                    out.append(Visual(link_name, "cylinder",
                                      (float(geom.cylinder.radius), float(geom.cylinder.length)),
                                      origin, rgba))
                elif geom.sphere is not None:
                    out.append(Visual(link_name, "sphere", (float(geom.sphere.radius),), origin,
                                      rgba))
                elif geom.mesh is not None:
                    scale = geom.mesh.scale if geom.mesh.scale is not None else (1.0, 1.0, 1.0)
                    out.append(Visual(link_name, "mesh", tuple(np.broadcast_to(
                        np.asarray(scale, float), (3,)).tolist()), origin, rgba,
                        geom.mesh.filename))
        return out


@lru_cache(maxsize=4)
def load_hand(urdf_path: str | Path = DEFAULT_URDF) -> InspireHand:
    """The hand for a URDF path, loaded once per process."""
    return InspireHand(urdf_path)


def open_hand() -> dict[str, float]:
    """All six actuated joints at zero (an open, flat hand with the thumb unrotated)."""
    return {name: 0.0 for name in ACTUATED_JOINTS}
