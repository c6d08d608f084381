"""Benchmark: FuncExtract's accuracy on synthetic exocentric images, per rule and threshold.

``python benchmarks/funcextract.py [--data DIR | --per-pair N]`` reads the exocentric
landmarks of a synthetic FAH-layout dataset (or writes one, exocentric split only, seed 0)
and prints, for the paper's rule over a range of τ (cosine) and for our ``first-extended``
rule over a range of τ (degrees), how often the chosen finger is the generator's functional
finger, overall and per true finger. The generator poses our Inspire hand in each task's
gesture with the functional fingertip on the tool, so its finger is known exactly.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

from gaafdex_core.data.synth.dataset import generate_dataset
from gaafdex_core.funcfinger import FuncExtractConfig, func_extract


def labelled_hands(root: Path) -> list[tuple[np.ndarray, str]]:
    """(21×2 landmarks in pixels, the generator's functional finger) of every exocentric
    image of a synthetic dataset."""
    hands = []
    for path in sorted(root.rglob("exocentric/*/*/*.landmarks.json")):
        rec = json.loads(path.read_text())
        finger = rec.get("synthetic", {}).get("functional_finger")
        if finger and rec.get("landmarks_px"):
            hands.append((np.asarray(rec["landmarks_px"], dtype=np.float64), finger))
    return hands


def accuracy(hands: list[tuple[np.ndarray, str]], config: FuncExtractConfig
             ) -> tuple[float, dict[str, tuple[int, int]]]:
    """Overall accuracy and, per true finger, (right, total)."""
    per: dict[str, list[int]] = {}
    for lm, truth in hands:
        right = func_extract(lm, config).finger == truth
        per.setdefault(truth, [0, 0])
        per[truth][0] += int(right)
        per[truth][1] += 1
    total = sum(n for _, n in per.values())
    return (sum(r for r, _ in per.values()) / max(1, total),
            {f: (r, n) for f, (r, n) in sorted(per.items())})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="a synthetic dataset (else one is written)")
    parser.add_argument("--per-pair", type=int, default=20, help="exocentric images per pair")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.data
        if root is None:
            root = Path(tmp) / "data"
            generate_dataset(root, per_pair=args.per_pair, seed=0, splits=("exocentric",),
                             progress=False)
        hands = labelled_hands(root)
    truths = Counter(f for _, f in hands)
    print(f"{len(hands)} synthetic exocentric hands; functional fingers: "
          + ", ".join(f"{f} {n}" for f, n in sorted(truths.items())))
    print("\n| rule | τ | accuracy | " + " | ".join(sorted(truths)) + " |")
    print("| --- | --- | --- |" + " --- |" * len(truths))
    rows = [FuncExtractConfig(rule="paper", tau=t) for t in (0.7, 0.8, 0.9, 0.95, 0.99)]
    rows += [FuncExtractConfig(rule="first-extended", tau_deg=t) for t in (20.0, 30.0, 40.0)]
    for cfg in rows:
        acc, per = accuracy(hands, cfg)
        tau = f"cos {cfg.tau:g}" if cfg.rule == "paper" else f"{cfg.tau_deg:g}°"
        cells = " | ".join(f"{r}/{n}" for r, n in per.values())
        print(f"| {cfg.rule} | {tau} | {100 * acc:.1f} % | {cells} |")


if __name__ == "__main__":
    main()
