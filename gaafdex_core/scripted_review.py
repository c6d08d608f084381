"""A scripted operator: drives the real review session (the app's code path, no browser) over
synthetic RGB-D scenes and corrects the model's proposals from the synthetic ground truth.

A proposal is wrong when its gesture is not the task–tool pair's published gesture, or when
its contact pixel lies off the functional part (GT heat below ``on_part``). The operator then
sets the right gesture and/or clicks the GT heatmap's peak (a pixel with valid depth), which
moves the contact there and replaces the heatmap with one centred on it, and accepts. Right
proposals are left unreviewed: the point is to collect what the model got wrong.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from gaafdex_core.capture import backproject_pixels
from gaafdex_core.errors import InputError
from gaafdex_core.records import ReviewStore
from gaafdex_core.review import PredictionCache, ReviewSession, scan_scenes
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
    path = Path(folder) / f"gt_{task}.png"
    g = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if g is None:
        raise InputError(path, None, "a synthetic scene's ground-truth heatmap (8-bit PNG)",
                         "missing or unreadable")
    return g.astype(np.float32) / 255.0


def scripted_review(scenes: str | Path, out: str | Path, predictions: PredictionCache, *,
                    on_part: float = ON_PART, operator: str = "scripted") -> ScriptedResult:
    """Review every scene × task of ``scenes`` into the store at ``out`` (see module doc)."""
    entries = scan_scenes(Path(scenes))
    session = ReviewSession(entries, ReviewStore(out), predictions, operator=operator,
                            hand=predictions.hand)
    result = ScriptedResult()
    for index, task in session.pairs():
        session.open_scene(index, task)
        result.seen += 1
        cap, state = session.capture, session.state
        assert cap is not None and state is not None
        gt = read_scene_gt(session.scene.folder, task)
        want = gesture_for(task, cap.tool) if cap.tool else None
        u, v = state.contact_pixel
        gesture_wrong = want is not None and state.gesture_id != want
        contact_wrong = gt[v, u] < on_part
        if not (gesture_wrong or contact_wrong):
            continue
        if gesture_wrong:
            session.set_gesture(want)
            result.gesture_fixed += 1
        if contact_wrong:
            score = np.where(np.isfinite(cap.depth_m), gt, -1.0)
            tv, tu = np.unravel_index(int(np.argmax(score)), score.shape)
            point = backproject_pixels(cap.depth_m, np.array([tu]), np.array([tv]),
                                       cap.intrinsics)[0]
            session.move_contact(point, (int(tu), int(tv)))
            result.contact_fixed += 1
        rec = session.accept()
        result.corrected.append(rec.record_id)
    return result


def retrain_check(work: str | Path, *, weak_per_pair: int = 12, eval_per_pair: int = 4,
                  scene_repeats: int = 6, scenes: Sequence[tuple[str, tuple[str, ...]]] | None
                  = None, weak_pairs: Sequence[tuple[str, str]] | None = None,
                  epochs: int = 4, lr: float = 2e-4, correction_weight: float = 1.0,
                  holdout_every: int = 3, seed: int = 0, workers: int | None = None,
                  control: bool = False, progress: bool = True) -> dict[str, Any]:
    """The whole loop, end to end, on synthetic data: the demo checkpoint's proposals over
    fresh RGB-D scenes, a scripted operator correcting the wrong ones through the review
    session, export, fine-tuning on the export's training part with weak data beside it,
    and scores before and after on the export's held-out part (same tools, other scenes)
    and on a synthetic test split the model was not tuned on. ``control`` also fine-tunes
    the same way on the weak data alone ("control"), to tell the corrections' share of the
    gain from that of more weak training."""
    from gaafdex_core.data.synth.dataset import (
        SCENES,
        SYNTH_PAIRS,
        generate_dataset,
        generate_scenes,
    )
    from gaafdex_core.evaluate import evaluate, evaluate_corrections
    from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT
    from gaafdex_core.predict import Predictor
    from gaafdex_core.records import export
    from gaafdex_core.train import TrainConfig, train

    work = Path(work)
    weak, test, scene_dir, review, run = (work / n for n in
                                          ("weak", "test", "scenes", "review", "run"))
    pairs = tuple(weak_pairs or SYNTH_PAIRS)
    generate_dataset(weak, per_pair=weak_per_pair, seed=seed, pairs=pairs, workers=workers,
                     progress=progress)
    generate_dataset(test, per_pair=eval_per_pair, seed=seed + 777, pairs=pairs,
                     splits=("test",), workers=workers, progress=progress)
    generate_scenes(scene_dir, seed=seed + 1000, scenes=scenes or SCENES,
                    repeats=scene_repeats)
    before = Predictor(DEMO_CHECKPOINT)
    operator = scripted_review(scene_dir, review, PredictionCache(before))
    export(ReviewStore(review))
    out: dict[str, Any] = {"scenes_seen": operator.seen, "corrected": len(operator.corrected),
                           "gesture_fixed": operator.gesture_fixed,
                           "contact_fixed": operator.contact_fixed}
    out["before"] = {
        "held_out": evaluate_corrections(review, predictor=before, holdout_every=holdout_every,
                                         quiet=not progress),
        "test": evaluate(test, DEMO_CHECKPOINT, latency_runs=1)}
    for name, corrections in (("after", review), ("control", None))[: 2 if control else 1]:
        folder = run if corrections else work / "run_control"
        cfg = TrainConfig(data=str(weak), out=str(folder), epochs=epochs, lr=lr, seed=seed,
                          corrections=str(corrections) if corrections else None,
                          correction_weight=correction_weight, holdout_every=holdout_every,
                          bf16=False, progress=progress)
        train(cfg, init=str(DEMO_CHECKPOINT))
        tuned = folder / json.loads((folder / "last.json").read_text())["last"]
        out[name] = {
            "held_out": evaluate_corrections(review, tuned, holdout_every=holdout_every,
                                             quiet=not progress),
            "test": evaluate(test, tuned, latency_runs=1), "checkpoint": str(tuned)}
    return out
