"""Test doubles and factories: a small deterministic stand-in for the model, for the session,
record and export tests (they then run without the backbone's weights), and a rendered
tabletop whose objects' pixels are known."""

from __future__ import annotations

import zlib

import numpy as np

from gaafdex_core.capture import CameraIntrinsics, RGBDCapture
from gaafdex_core.confidence import PARTS, Calibration, Logistic, assess, proposal_parts
from gaafdex_core.geometry import pose
from gaafdex_core.grasp import propose_grasp
from gaafdex_core.hand import InspireHand
from gaafdex_core.meshes import MeshPart, primitive_mesh
from gaafdex_core.objects import SceneObjects, Target, masked_heat
from gaafdex_core.proposal import GraspProposal
from gaafdex_core.render import look_at, render
from gaafdex_core.taxonomy import TASKS, gesture_for


def one_part_calibration(part: str = "task_probability", weight: float = 4.0) -> Calibration:
    """A real calibration that reads one part (about 0.5 on average): its contact factor is
    sigmoid(weight · (part − 0.5)), its gesture factor 1 (for the fake, whose task score
    varies per capture × task)."""
    weights = np.zeros(len(PARTS))
    weights[PARTS.index(part)] = weight
    half, one = np.full(len(PARTS), 0.5), np.ones(len(PARTS))
    return Calibration(Logistic(half, one, weights, 0.0),
                       Logistic(half, one, np.zeros(len(PARTS)), 30.0))


class FakePredictor:
    """Proposes what a model might: per task, a Gaussian heatmap (σ 12 px) on a valid-depth
    pixel that moves with the task, the published gesture of the capture's task–tool pair
    (else gesture 0), and the real post-processing. Counts its calls."""

    name = "fake model"
    version = "fake (epoch 0) sha256:000000000000"

    def __init__(self, *, by_tool: bool = False, calibration: Calibration | None = None
                 ) -> None:
        self.calls: list[tuple[str, str]] = []
        #: the confidence's (its parts are the real ones of the fake's proposal; the task
        #: score is :meth:`task_score`)
        self.calibration = calibration
        #: with a tool named and no object, take the candidate :meth:`tool_choice` names (a
        #: stand-in for the tool classifier), else the largest
        self.by_tool = by_tool

    @staticmethod
    def tool_choice(tool: str, candidates: int) -> int:
        """The candidate the fake takes for a named tool: its index in TOOLS, modulo."""
        from gaafdex_core.taxonomy import TOOLS

        return TOOLS.index(tool) % candidates

    @staticmethod
    def task_score(capture_id: str, task: str) -> float:
        """The fake's task score: 0.05 … 0.95, fixed by the capture id and the task."""
        return 0.05 + 0.9 * (zlib.crc32(f"{capture_id}/{task}".encode()) % 1000) / 1000

    def heatmap(self, capture: RGBDCapture, task: str) -> np.ndarray:
        """The task's heatmap: H×W float32 in [0, 1], peaking at a pixel with valid depth."""
        v, u = np.nonzero(capture.valid_depth)
        order = np.lexsort((u, v))
        pick = order[int(len(order) * (0.35 + 0.05 * TASKS.index(task)))]
        yy, xx = np.mgrid[0:capture.height, 0:capture.width]
        return np.exp(-((xx - u[pick]) ** 2 + (yy - v[pick]) ** 2) / (2 * 12.0 ** 2)
                      ).astype(np.float32)

    def predict(self, capture: RGBDCapture, task: str, *, hand: InspireHand | None = None,
                target: Target | None = None, objects: SceneObjects | None = None,
                tool: str | None = None, use_tools: bool = True
                ) -> tuple[GraspProposal, dict[str, np.ndarray]]:
        """A proposal and its maps, like :meth:`gaafdex_core.predict.Predictor.predict`: on
        an object (``target``, or with ``objects`` the largest candidate) the heat is masked
        to it; a tool fixes the gesture."""
        self.calls.append((capture.capture_id, task))
        heat = self.heatmap(capture, task)
        if target is None and objects is not None and objects.objects:
            k = self.tool_choice(tool, len(objects.objects)) if self.by_tool and tool else 0
            target = Target.of(objects.objects[k])
        if target is not None and target.mask is not None:
            heat = masked_heat(heat, target.mask)
            if not (heat * target.mask).any():  # the task's peak is elsewhere: the object's
                heat = target.mask.astype(np.float32)
        tool = tool if tool is not None else capture.tool
        told = gesture_for(task, tool) if tool else None
        gid = told or 0
        scores = np.full(14, 0.01, np.float32)
        scores[gid] = 1 - 0.01 * 13
        proposal = propose_grasp(capture, heat, task, gesture_id=gid, hand=hand,
                                 contact_mask=None if target is None else target.mask,
                                 gesture_scores=scores.tolist(), model=self.name,
                                 source=capture.source,
                                 gesture_source="heads" if told is None else f"tool: {tool}")
        proposal.tool = tool
        proposal.object = None if target is None else target.to_json()
        parts = proposal_parts(capture, proposal, heat,
                               task_score=self.task_score(capture.capture_id, task),
                               mask=None if target is None else target.mask,
                               box=None if target is None else target.box,
                               gesture_given=tool is not None, hand=hand)
        proposal.confidence = assess(parts, self.calibration)
        return proposal, {"fine": heat, "coarse": heat, "gesture_scores": scores}


TABLETOP_INTRINSICS = CameraIntrinsics(320, 240, 300.0, 300.0, 160.0, 120.0)


def _part(kind: str, size: tuple[float, ...], at: tuple[float, float, float],
          rgb: tuple[float, float, float]) -> MeshPart:
    v, f = primitive_mesh(kind, size)
    return MeshPart(kind, v, f, rgb).transformed(pose(t=at))


def tabletop(*, nan_fraction: float = 0.0, with_pose: bool = True) -> tuple[RGBDCapture, dict]:
    """A 1 m table (z = 0) with a box, a can and a ball standing apart on it, a wall behind,
    seen from 0.55 m; returns the capture and each object's true pixel mask."""
    parts = [
        _part("box", (0.9, 1.2, 0.02), (0.0, 0.0, -0.01), (0.5, 0.5, 0.5)),   # table top
        _part("box", (0.02, 1.6, 1.0), (-0.5, 0.0, 0.3), (0.6, 0.5, 0.7)),   # wall behind
        _part("box", (0.06, 0.10, 0.12), (0.0, -0.12, 0.06), (0.9, 0.2, 0.2)),
        _part("cylinder", (0.035, 0.11), (0.0, 0.05, 0.055), (0.2, 0.8, 0.2)),
        _part("sphere", (0.04,), (0.08, 0.18, 0.04), (0.2, 0.2, 0.9)),
    ]
    T = look_at((0.45, 0.0, 0.35), (0.0, 0.02, 0.03))
    r = render(parts, TABLETOP_INTRINSICS, T)
    depth = r.depth_m.astype(np.float32)
    if nan_fraction:  # holes as a depth sensor makes them: blobs, not single pixels
        import cv2

        rng = np.random.default_rng(3)
        holes = np.zeros(depth.shape, np.uint8)
        while holes.mean() < nan_fraction:
            c = (int(rng.integers(0, TABLETOP_INTRINSICS.width)),
                 int(rng.integers(0, TABLETOP_INTRINSICS.height)))
            cv2.circle(holes, c, int(rng.integers(1, 4)), 1, -1)
        depth[holes > 0] = np.nan
    masks = {name: r.part == i for i, name in ((2, "box"), (3, "can"), (4, "ball"))}
    cap = RGBDCapture(r.color, depth, TABLETOP_INTRINSICS, T if with_pose else np.eye(4),
                      capture_id="table")
    return cap, masks
