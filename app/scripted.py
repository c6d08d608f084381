"""A scripted operator, for tests and benchmarks: drives the real review session (the app's
code path, no browser) over synthetic RGB-D scenes and corrects the model's proposals from
the synthetic ground truth.

A proposal is wrong when its gesture is not the task–tool pair's published gesture, or when
its contact pixel lies off the functional part (GT heat below ``on_part``). The operator then
sets the right gesture and/or clicks the GT heatmap's peak (a pixel with valid depth), which
moves the contact there and replaces the heatmap with one centred on it, and accepts. Right
proposals are left unreviewed: the point is to collect what the model got wrong. The scenes'
own tools do not fix the gesture here (as for a capture that names no tool), so the model's
gestures are what is reviewed. The model sees the whole image (one tool per scene), or, with
``choose_tool``, the operator first chooses the object candidate holding most of the GT heat
(the tool, among clutter), as one would in the Object dropdown, and the record is made on
that candidate (exported as its crop).

    python -m gaafdex_app.scripted --scenes SCENES --out REVIEW [--checkpoint CK] [--choose-tool]

reviews a folder of synthetic scenes (``gaafdex synth scenes``) with a checkpoint's proposals
and exports the records, for ``gaafdex train --corrections REVIEW``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gaafdex_app.predictions import WHOLE, PredictionCache
from gaafdex_app.scenes import scan_scenes
from gaafdex_app.session import ReviewSession
from gaafdex_core.errors import InputError
from gaafdex_core.export import export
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
                    on_part: float = ON_PART, operator: str = "scripted",
                    choose_tool: bool = False, only: set[tuple[str, str]] | None = None,
                    accept_right: bool = False, default_choice: str = WHOLE
                    ) -> ScriptedResult:
    """Review every scene × task of ``scenes`` into the store at ``out`` (see module doc);
    ``only``: just these (capture id, task) pairs (a review budget spent in some order);
    ``accept_right``: a right proposal is accepted as it is (a record too), not left;
    ``default_choice``: the object each proposal starts on (``auto``: the app's default)."""
    entries = scan_scenes(Path(scenes))
    session = ReviewSession(entries, ReviewStore(out), predictions, operator=operator,
                            hand=predictions.hand, capture_tools=False,
                            default_choice=default_choice)
    result = ScriptedResult()
    for index, task in session.pairs():
        if only is not None and (entries[index].capture_id, task) not in only:
            continue
        session.open_scene(index, task)
        result.seen += 1
        cap, state = session.capture, session.state
        assert cap is not None and state is not None
        gt = read_scene_gt(session.scene.folder, task)
        if choose_tool:
            tool = session.objects().holding_most(gt)
            if tool is None:
                continue  # no candidate on the tool: nothing an operator could choose
            session.choose(str(tool.id))
            state = session.state
            assert state is not None
        want = gesture_for(task, cap.tool) if cap.tool else None
        u, v = state.grasp.contact_pixel
        gesture_wrong = want is not None and state.grasp.gesture_id != want
        contact_wrong = gt[v, u] < on_part
        if not (gesture_wrong or contact_wrong):
            if accept_right:
                session.accept()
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


def main(argv: Sequence[str] | None = None) -> int:
    """The command line of the module doc."""
    from gaafdex_core.predict import Predictor

    ap = argparse.ArgumentParser(prog="python -m gaafdex_app.scripted",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", required=True, help="synthetic scenes (gaafdex synth scenes)")
    ap.add_argument("--out", required=True, help="the review folder (records and export)")
    ap.add_argument("--checkpoint", help="whose proposals (default: the demo checkpoint)")
    ap.add_argument("--choose-tool", action="store_true",
                    help="choose the tool's object candidate first (scenes with clutter)")
    ap.add_argument("--on-part", type=float, default=ON_PART,
                    help=f"GT heat below which a contact is wrong (default {ON_PART})")
    args = ap.parse_args(argv)
    try:
        if not 0.0 < args.on_part <= 1.0:
            raise InputError(None, "--on-part", "a share of the GT heat in (0, 1]", args.on_part)
        op = scripted_review(args.scenes, args.out, PredictionCache(Predictor(args.checkpoint)),
                             on_part=args.on_part, choose_tool=args.choose_tool)
        paths = export(ReviewStore(args.out))
    except InputError as err:
        print(f"{ap.prog}: error: {err}", file=sys.stderr)
        return 2
    print(f"{op.seen} scene × task pairs seen, {len(op.corrected)} corrected (gesture "
          f"{op.gesture_fixed}, contact {op.contact_fixed}); export: {paths['root']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
