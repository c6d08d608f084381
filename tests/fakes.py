"""Test doubles: a small deterministic stand-in for the model, for the session, record and
export tests (they then run without the backbone's weights)."""

from __future__ import annotations

import numpy as np

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.grasp import GraspProposal, propose_grasp
from gaafdex_core.hand import InspireHand
from gaafdex_core.taxonomy import TASKS, gesture_for


class FakePredictor:
    """Proposes what a model might: per task, a Gaussian heatmap (σ 12 px) on a valid-depth
    pixel that moves with the task, the published gesture of the capture's task–tool pair
    (else gesture 0), and the real post-processing. Counts its calls."""

    name = "fake model"
    version = "fake (epoch 0) sha256:000000000000"

    def __init__(self) -> None:
        self.calls: list[tuple[str, str]] = []

    def heatmap(self, capture: RGBDCapture, task: str) -> np.ndarray:
        """The task's heatmap: H×W float32 in [0, 1], peaking at a pixel with valid depth."""
        v, u = np.nonzero(capture.valid_depth)
        order = np.lexsort((u, v))
        pick = order[int(len(order) * (0.35 + 0.05 * TASKS.index(task)))]
        yy, xx = np.mgrid[0:capture.height, 0:capture.width]
        return np.exp(-((xx - u[pick]) ** 2 + (yy - v[pick]) ** 2) / (2 * 12.0 ** 2)
                      ).astype(np.float32)

    def predict(self, capture: RGBDCapture, task: str, *, hand: InspireHand | None = None
                ) -> tuple[GraspProposal, dict[str, np.ndarray]]:
        """A proposal and its maps, like :meth:`gaafdex_core.predict.Predictor.predict`."""
        self.calls.append((capture.capture_id, task))
        heat = self.heatmap(capture, task)
        gid = (gesture_for(task, capture.tool) if capture.tool else None) or 0
        scores = np.full(14, 0.01, np.float32)
        scores[gid] = 1 - 0.01 * 13
        proposal = propose_grasp(capture, heat, task, gesture_id=gid, hand=hand,
                                 gesture_scores=scores.tolist(), model=self.name,
                                 source=capture.source)
        return proposal, {"fine": heat, "coarse": heat, "gesture_scores": scores}
