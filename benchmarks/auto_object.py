"""Benchmark: how often prediction with no object named ("auto") chooses the tool, by each
rule for scoring a candidate, on synthetic cluttered RGB-D scenes.

``python benchmarks/auto_object.py [--repeats 4] [--seed 5151] [--checkpoint CK] [--clutter 2 6]
[--look real]`` renders every synthetic task–tool pair ``--repeats`` times as a scene among
``--clutter`` other objects (boxes, cans, fruit, other tools; ``crops.scenes``), finds
the object candidates, and scores each candidate's crop for the scene's task by every rule
of :data:`~gaafdex_core.model.inference.SCORE_RULES`. A choice is right when it is the candidate
holding most of the GT heat (the tool, as an operator would choose it). Per rule: the
fraction of scenes chosen right, and of those where the tool is among more than two
candidates. Synthetic data only: the real captures are not used.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from crops import scenes  # benchmarks/crops.py: the same synthetic scenes and their tool

from gaafdex_core.data.synth.dataset import SYNTH_PAIRS
from gaafdex_core.model.inference import SCORE_RULES, task_scores
from gaafdex_core.predict import Predictor
from gaafdex_core.taxonomy import TASKS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--seed", type=int, default=5151)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--clutter", type=int, nargs=2, default=[2, 6])
    ap.add_argument("--look", default="real")
    args = ap.parse_args()
    pred = Predictor(args.checkpoint)
    right: dict[str, list[bool]] = {r: [] for r in SCORE_RULES}
    crowded: dict[str, list[bool]] = {r: [] for r in SCORE_RULES}
    skipped, single, n_cands = 0, 0, []
    t0 = time.perf_counter()
    for sc in scenes(args.repeats, args.seed, clutter=(args.clutter[0], args.clutter[1]),
                     look=args.look):
        task, capture, targets, tool_id = sc.task, sc.capture, sc.targets, sc.best
        if tool_id is None:
            skipped += 1
            continue
        n_cands.append(len(targets))
        if len(targets) == 1:
            single += 1
        shared = pred.features(pred.target_images(capture, targets))
        t = torch.full((len(targets),), TASKS.index(task))
        with torch.no_grad():
            out = pred.heads.ego_task(shared, t)
        for rule in SCORE_RULES:
            ok = int(np.argmax(task_scores(out, t, rule).numpy())) == tool_id
            right[rule].append(ok)
            if len(targets) > 2:
                crowded[rule].append(ok)
    n = len(right[SCORE_RULES[0]])
    print(f"{n} synthetic scenes ({len(SYNTH_PAIRS)} pairs × {args.repeats}, seed {args.seed}, "
          f"clutter {args.clutter[0]}–{args.clutter[1]}, look {args.look}; {skipped} without a "
          f"candidate on the tool, {single} with one candidate; candidates per scene: median "
          f"{np.median(n_cands):.0f}, max {max(n_cands)}; {time.perf_counter() - t0:.0f} s)\n")
    n_crowded = len(crowded[SCORE_RULES[0]])
    print(f"| candidate score | tool chosen (all {n}) | tool chosen (> 2 candidates, "
          f"{n_crowded}) |")
    print("| --- | --- | --- |")
    for rule in SCORE_RULES:
        print(f"| {rule} | {np.mean(right[rule]):.0%} | "
              f"{np.mean(crowded[rule]) if crowded[rule] else float('nan'):.0%} |")


if __name__ == "__main__":
    main()
