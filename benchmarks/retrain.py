"""Closing the loop, measured: the demo checkpoint, corrected by a scripted operator through
the real review session on fresh synthetic RGB-D scenes, fine-tuned on the export, scored
before and after (gaafdex_core.scripted_review.retrain_check).

    python benchmarks/retrain.py [--scene-repeats 6] [--weak-per-pair 12] [--epochs 4]

Prints KLD / SIM / NSS and gesture accuracy on the export's held-out corrected scenes (same
tools, other scenes) and on a synthetic test split: before, after, and for a control
fine-tuned the same way on the weak data alone.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gaafdex_app.predictions import PredictionCache
from gaafdex_app.scripted import scripted_review
from gaafdex_core.data.corrections import DEFAULT_HOLDOUT_EVERY
from gaafdex_core.data.synth.dataset import SCENES, SYNTH_PAIRS, generate_dataset, generate_scenes
from gaafdex_core.evaluate import evaluate, evaluate_corrections
from gaafdex_core.export import export
from gaafdex_core.io import read_json
from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT
from gaafdex_core.model.config import OUR_RECIPE, TrainConfig
from gaafdex_core.predict import Predictor
from gaafdex_core.records import ReviewStore
from gaafdex_core.train import train


def retrain_check(work: str | Path, *, weak_per_pair: int = 12, eval_per_pair: int = 4,
                  scene_repeats: int = 6, scenes: Sequence[tuple[str, tuple[str, ...]]] | None
                  = None, weak_pairs: Sequence[tuple[str, str]] | None = None,
                  epochs: int = 4, lr: float = 2e-4, correction_weight: float = 1.0,
                  holdout_every: int = DEFAULT_HOLDOUT_EVERY, seed: int = 0,
                  workers: int | None = None,
                  control: bool = False, progress: bool = True) -> dict[str, Any]:
    """The whole loop, end to end, on synthetic data: the demo checkpoint's proposals over
    fresh RGB-D scenes, a scripted operator correcting the wrong ones through the review
    session, export, fine-tuning on the export's training part with weak data beside it,
    and scores before and after on the export's held-out part (same tools, other scenes)
    and on a synthetic test split the model was not tuned on. ``control`` also fine-tunes
    the same way on the weak data alone ("control"), to tell the corrections' share of the
    gain from that of more weak training."""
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
        # fine-tuned with the recipe the demo checkpoint was trained with
        recipe = dict(OUR_RECIPE, lr=lr)
        cfg = TrainConfig(data=str(weak), out=str(folder), epochs=epochs, seed=seed,
                          corrections=str(corrections) if corrections else None,
                          correction_weight=correction_weight, holdout_every=holdout_every,
                          bf16=False, progress=progress, val_every=min(10, weak_per_pair),
                          **recipe)
        train(cfg, init=str(DEMO_CHECKPOINT))
        tuned = folder / read_json(folder / "last.json")["last"]
        out[name] = {
            "held_out": evaluate_corrections(review, tuned, holdout_every=holdout_every,
                                             quiet=not progress),
            "test": evaluate(test, tuned, latency_runs=1), "checkpoint": str(tuned)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", help="keep everything here (default: a temporary folder)")
    ap.add_argument("--scene-repeats", type=int, default=6, help="scenes per sample scene")
    ap.add_argument("--weak-per-pair", type=int, default=12)
    ap.add_argument("--eval-per-pair", type=int, default=4)
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--lr", type=float, default=2e-4)
    ap.add_argument("--correction-weight", type=float, default=1.0)
    ap.add_argument("--no-control", action="store_true",
                    help="skip the control run (fine-tuned on the weak data alone)")
    ap.add_argument("--json", help="also write the result here")
    args = ap.parse_args()
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="gaafdex_retrain_"))
    t0 = time.perf_counter()
    r = retrain_check(work, weak_per_pair=args.weak_per_pair, eval_per_pair=args.eval_per_pair,
                      scene_repeats=args.scene_repeats, epochs=args.epochs, lr=args.lr,
                      correction_weight=args.correction_weight, control=not args.no_control,
                      progress=False)
    minutes = (time.perf_counter() - t0) / 60
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=2, default=str) + "\n")
    held_n = r["before"]["held_out"]["records"]
    test_n = r["before"]["test"]["images"]
    print(f"scenes × tasks seen {r['scenes_seen']}, corrected {r['corrected']} (gesture "
          f"{r['gesture_fixed']}, contact {r['contact_fixed']}); held out {held_n}; "
          f"{args.epochs} epochs, lr {args.lr}, correction weight {args.correction_weight}; "
          f"{minutes:.1f} min in all\n")
    print("| split | checkpoint | KLD ↓ | SIM ↑ | NSS ↑ | gesture accuracy |")
    print("| --- | --- | --- | --- | --- | --- |")
    for split, name in (("held_out", f"held-out corrected scenes ({held_n})"),
                        ("test", f"synthetic test split ({test_n})")):
        for when in ("before", "after", "control"):
            if when not in r:
                continue
            m = r[when][split]
            f = m["fine"]
            acc = m["gesture_accuracy"]
            acc = acc["overall"] if isinstance(acc, dict) else acc
            label = {"before": "demo (before)", "after": "fine-tuned on corrections",
                     "control": "control: weak data only"}[when]
            print(f"| {name} | {label} | {f['KLD']:.3f} | {f['SIM']:.3f} | {f['NSS']:.3f} | "
                  f"{100 * acc:.1f} % |")
    b, a = r["before"]["held_out"], r["after"]["held_out"]
    print(f"\nheld-out gains: KLD {b['fine']['KLD'] - a['fine']['KLD']:+.3f} (lower is better), "
          f"gesture accuracy {100 * (a['gesture_accuracy'] - b['gesture_accuracy']):+.1f} "
          "points")
    bt, at = r["before"]["test"], r["after"]["test"]
    d_acc = at["gesture_accuracy"]["overall"] - bt["gesture_accuracy"]["overall"]
    print(f"test split change: KLD {at['fine']['KLD'] - bt['fine']['KLD']:+.3f}, gesture "
          f"accuracy {100 * d_acc:+.1f} points")
    print(f"work folder: {work}")


if __name__ == "__main__":
    main()
