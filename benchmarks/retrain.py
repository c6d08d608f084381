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
from pathlib import Path

from gaafdex_core.scripted_review import retrain_check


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
