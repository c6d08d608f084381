"""Benchmark: labels for free — synthetic RGB-D captures of the scanned drill, registered
(``gaafdex tools label``) and written as corrections, fine-tune the demo; does the model
then put the contact on the trigger by itself (no ``--tools``)?

``python benchmarks/labels_for_free.py [--work DIR] [--ks 0 10 20 40] [--test 30]
[--epochs 3] [--weight 1]``

Captures: cluttered real-look scenes of the drill where the scan is drawn (seed 5151 for
the labelled pool, 5252 for the held-out test), RealSense-like depth. For K of the pool's
captures the labels are what registration gives (:func:`~gaafdex_core.registration.
registered_labels`: a trusted fit's press and hold regions on the drill's crop; no operator,
no GT); the demo is fine-tuned on them beside the weak set of benchmarks/real_loop.py
(3 epochs, lr 2e-4, the last epoch). Scored on the test scenes without known tools: the
heads' map on the drill's candidate (the one holding most GT heat), its peak on the GT
region of press and of hold. Synthetic data only.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from real_loop import fine_tune_export, weak_data  # benchmarks/real_loop.py
from registration import scan_scenes  # benchmarks/registration.py

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.data.synth.render_samples import EgoSample
from gaafdex_core.export import export_labelled
from gaafdex_core.known_tools import load_known_tool
from gaafdex_core.objects import Target, find_objects
from gaafdex_core.predict import Predictor
from gaafdex_core.registration import registered_labels

SCAN = Path(__file__).with_name("scans") / "ycb_035_power_drill.yaml"
TASKS = ("press", "hold")


def score(checkpoint: Path | None, test: list[tuple[RGBDCapture, EgoSample]]
          ) -> dict[str, float]:
    pred = Predictor(checkpoint, choose_by="task")
    hits: dict[str, list[bool]] = {t: [] for t in TASKS}
    for cap, ego in test:
        cand = find_objects(cap).holding_most(ego.heatmaps["press"] + ego.heatmaps["hold"])
        for task in TASKS:
            if cand is None:
                hits[task].append(False)
                continue
            heat = pred.target_maps(cap, task, [Target.of(cand)])[0]["fine"]
            v, u = np.unravel_index(int(np.argmax(heat)), heat.shape)
            hits[task].append(bool(ego.region_masks[task][v, u]))
    return {t: float(np.mean(h)) for t, h in hits.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work")
    ap.add_argument("--ks", nargs="+", type=int, default=[0, 10, 20, 40])
    ap.add_argument("--test", type=int, default=30)
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--lr", type=float, default=2e-4)
    ap.add_argument("--weight", type=float, default=1.0)
    ap.add_argument("--json")
    args = ap.parse_args()
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="gaafdex_lff_"))
    t0 = time.perf_counter()
    tool = load_known_tool(SCAN)
    pool = [(cap, ego) for _, cap, ego in scan_scenes(5151, max(args.ks))]
    test = [(cap, ego) for _, cap, ego in scan_scenes(5252, args.test)]
    labels = [registered_labels(cap, [tool]) for cap, _ in pool]
    print(f"pool {len(pool)} captures, {sum(bool(x) for x in labels)} with a trusted fit, "
          f"{sum(len(x) for x in labels)} labelled crops; test {len(test)}", flush=True)
    weak = weak_data(work, 8)
    rows = []
    for k in args.ks:
        ck = None
        if k:
            export = work / f"labels_{k}"
            export_labelled([c for x in labels[:k] for c in x], export)
            ck = fine_tune_export(export, work / f"run_{k}", weak, epochs=args.epochs,
                                  lr=args.lr, weight=args.weight)
        s = score(ck, test)
        n = sum(len(x) for x in labels[:k])
        rows.append({"K": k, "crops": n, **s})
        print(f"K={k} ({n} crops): press {100 * s['press']:.0f} %, hold {100 * s['hold']:.0f} %",
              flush=True)
    print("\n| K registered captures | labelled crops | contact on the trigger (press) | "
          "on the grip (hold) |\n| --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['K']} | {r['crops']} | {100 * r['press']:.0f} % | {100 * r['hold']:.0f} % |")
    print(f"\n{(time.perf_counter() - t0) / 60:.1f} min; work folder {work}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
