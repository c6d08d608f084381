"""Benchmark: synthetic rendering rates (exocentric, egocentric, scene) and a full dataset.

``python benchmarks/synth.py`` prints images per second for each kind (median of repeated
single-process runs); ``--dataset N`` also generates an N-per-pair dataset (17 pairs: N
exocentric + N egocentric + N/2 test images each; N = 47 gives ~2,000 images) with the
default worker count and prints its wall time. Target: ~2,000 images within 10 minutes on the
2-core dev machine; with clutter (``--clutter 2 6``) and the real look (``--look real``),
issue 12, ≥ 3 images/s per core: measure that on one core with ``taskset -c 0 python
benchmarks/synth.py --samples 1 --dataset 4 --clutter 2 6 --look real --workers 1``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from gaafdex_core.data.synth.dataset import default_workers, generate_dataset
from gaafdex_core.data.synth.render_samples import render_ego, render_exo, render_scene
from gaafdex_core.data.synth.tools import SYNTH_PAIRS
from gaafdex_core.hand import load_hand


def rate(fn, n: int) -> float:
    """Images per second: n calls, each on its own pair and seed; the median call time."""
    times = []
    for i in range(n):
        task, tool = SYNTH_PAIRS[i % len(SYNTH_PAIRS)]
        t0 = time.perf_counter()
        fn(task, tool, np.random.default_rng(i))
        times.append(time.perf_counter() - t0)
    return 1.0 / statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=34, help="renders per kind")
    parser.add_argument("--dataset", type=int, default=0, metavar="N",
                        help="also time a full dataset with N images per pair")
    parser.add_argument("--clutter", type=int, nargs=2, default=(0, 0), metavar=("LO", "HI"),
                        help="the dataset's clutter (as gaafdex synth dataset)")
    parser.add_argument("--look", default="plain", help="the dataset's look: plain | real")
    parser.add_argument("--workers", type=int, default=None,
                        help="the dataset's processes (default: as gaafdex synth dataset)")
    args = parser.parse_args()
    hand = load_hand()
    render_exo("drill", "press", np.random.default_rng(0), hand)  # warm caches and imports
    rows = [
        ("exocentric (tool + posed hand + landmarks)",
         rate(lambda t, o, r: render_exo(o, t, r, hand), args.samples)),
        ("egocentric, train (tool alone)", rate(lambda t, o, r: render_ego(o, r), args.samples)),
        ("egocentric, test (+ GT heatmap)",
         rate(lambda t, o, r: render_ego(o, r, task=t), args.samples)),
        ("egocentric, train, clutter 2–6",
         rate(lambda t, o, r: render_ego(o, r, clutter=(2, 6)), args.samples)),
        ("egocentric, test, clutter 2–6",
         rate(lambda t, o, r: render_ego(o, r, task=t, clutter=(2, 6)), args.samples)),
        ("egocentric, train, clutter 2–6, real look",
         rate(lambda t, o, r: render_ego(o, r, clutter=(2, 6), look="real"), args.samples)),
        ("egocentric, test, clutter 2–6, real look",
         rate(lambda t, o, r: render_ego(o, r, task=t, clutter=(2, 6), look="real"),
              args.samples)),
        ("exocentric, real look",
         rate(lambda t, o, r: render_exo(o, t, r, hand, look="real"), args.samples)),
        ("RGB-D scene (+ distractors, D435 noise)",
         rate(lambda t, o, r: render_scene(o, (t,), r, "bench"), args.samples)),
    ]
    print(f"{'render, one process':44s} {'images/s':>9s}")
    print("-" * 54)
    for name, r in rows:
        print(f"{name:44s} {r:9.2f}")
    if args.dataset:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            manifest = generate_dataset(Path(tmp), per_pair=args.dataset, seed=0,
                                        progress=False, clutter=tuple(args.clutter),
                                        look=args.look, workers=args.workers)
            wall = time.perf_counter() - t0
        workers = args.workers or default_workers()
        rate_all = manifest["images"] / wall
        print(f"\nfull dataset (clutter {args.clutter[0]}–{args.clutter[1]}, look {args.look}, "
              f"{workers} process(es)): {manifest['images']} images ({manifest['counts']}) in "
              f"{wall:.0f} s = {rate_all:.2f} images/s = {rate_all / workers:.2f} per process")


if __name__ == "__main__":
    main()
