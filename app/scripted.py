"""A scripted operator, for tests and benchmarks: drives the real review session (the app's
code path, no browser) over synthetic RGB-D scenes and corrects the model's proposals from
the synthetic ground truth.

A proposal is wrong when its gesture is not the task–tool pair's published gesture, or when
its contact pixel lies off the functional part (GT heat below ``on_part``). The operator then
sets the right gesture and/or clicks the GT heatmap's peak (a pixel with valid depth), which
moves the contact there and replaces the heatmap with one centred on it, and accepts. Right
proposals are left unreviewed: the point is to collect what the model got wrong. The scenes'
own tools do not fix the gesture here (as for a capture that names no tool), so the model's
gestures are what is reviewed; the model sees the whole image (one tool per scene).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gaafdex_app.predictions import WHOLE, PredictionCache
from gaafdex_app.scenes import scan_scenes
from gaafdex_app.session import ReviewSession
from gaafdex_core.io import read_heatmap
from gaafdex_core.records import ReviewStore
from gaafdex_core.taxonomy import gesture_for

ON_PART = 0.3


@dataclass
class ScriptedResult:
    """What the operator did: scene × task pairs seen, and which were corrected and how."""

    seen: int = 0
    corrected: list[str] = field(default_factory=list)
    gesture_fixed: int = 0
    contact_fixed: int = 0


def read_scene_gt(folder: Path, task: str) -> np.ndarray:
    """A synthetic scene's ``gt_<task>.png`` as H×W in [0, 1]."""
    return read_heatmap(Path(folder) / f"gt_{task}.png")


def scripted_review(scenes: str | Path, out: str | Path, predictions: PredictionCache, *,
                    on_part: float = ON_PART, operator: str = "scripted") -> ScriptedResult:
    """Review every scene × task of ``scenes`` into the store at ``out`` (see module doc)."""
    entries = scan_scenes(Path(scenes))
    session = ReviewSession(entries, ReviewStore(out), predictions, operator=operator,
                            hand=predictions.hand, capture_tools=False, default_choice=WHOLE)
    result = ScriptedResult()
    for index, task in session.pairs():
        session.open_scene(index, task)
        result.seen += 1
        cap, state = session.capture, session.state
        assert cap is not None and state is not None
        gt = read_scene_gt(session.scene.folder, task)
        want = gesture_for(task, cap.tool) if cap.tool else None
        u, v = state.grasp.contact_pixel
        gesture_wrong = want is not None and state.grasp.gesture_id != want
        contact_wrong = gt[v, u] < on_part
        if not (gesture_wrong or contact_wrong):
            continue
        if gesture_wrong:
            assert want is not None
            session.set_gesture(want)
            result.gesture_fixed += 1
        if contact_wrong:
            score = np.where(np.isfinite(cap.depth_m), gt, -1.0)
            tv, tu = np.unravel_index(int(np.argmax(score)), score.shape)
            session.move_contact((int(tu), int(tv)))
            result.contact_fixed += 1
        rec = session.accept()
        result.corrected.append(rec.record_id)
    return result
