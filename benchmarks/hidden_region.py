"""Benchmark: how much of the functional region the hand hides in the exocentric images, per
task–tool pair (a scanned tool's apart).

``python benchmarks/hidden_region.py [--samples 12] [--seed 3030] [--look plain]
[--scans TOOL.yaml …] [--pairs TASK/TOOL …] [--max-hidden SHARE]`` renders ``--samples``
exocentric images of every synthetic pair (with ``--scans``, until that many of a scanned
tool's are among them too) and prints, per pair, the median and mean share of the region's
projection covered by the hand
(:attr:`~gaafdex_core.data.synth.render_samples.ExoSample.hidden_region`) and the region's
median size in pixels; ``--max-hidden`` renders them with that option of ``render_exo``
(``gaafdex synth dataset --exo-max-hidden``). The part prototype is taken from the tokens
around the functional fingertip in these images: where the hand hides most of a small part,
the prototype holds more finger than part (docs/model.md, "The scanned drill on synthetic
scenes").
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gaafdex_core.data.synth.dataset import parse_pairs
from gaafdex_core.data.synth.render_samples import render_exo
from gaafdex_core.data.synth.scanned import load_scan
from gaafdex_core.data.synth.tools import SYNTH_PAIRS
from gaafdex_core.errors import InputError
from gaafdex_core.hand import load_hand


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=12, help="images per pair (and per scan)")
    ap.add_argument("--seed", type=int, default=3030)
    ap.add_argument("--look", default="plain", help="plain | real")
    ap.add_argument("--scans", nargs="+", default=[], help="scanned tools' YAML files")
    ap.add_argument("--pairs", nargs="+", default=None, metavar="TASK/TOOL",
                    help="only these pairs, as gaafdex synth dataset --pairs (default: all)")
    ap.add_argument("--max-hidden", type=float, default=None, metavar="SHARE")
    args = ap.parse_args()
    try:
        pairs = parse_pairs(args.pairs)
    except InputError as err:
        ap.error(str(err))
    if args.max_hidden is not None and not 0.0 <= args.max_hidden <= 1.0:
        ap.error(f"--max-hidden: a share in [0, 1], got {args.max_hidden}")
    hand = load_hand()
    scans = tuple(args.scans)
    scanned_tools = {load_scan(y).tool for y in scans}
    rows: dict[str, list[tuple[float, int]]] = {}
    t0 = time.perf_counter()
    for i, (task, tool) in enumerate(SYNTH_PAIRS):
        if (task, tool) not in pairs:
            continue
        kinds = ["procedural", "scan"] if tool in scanned_tools else ["procedural"]
        for k in range(50 * args.samples):
            s = render_exo(tool, task, np.random.default_rng([args.seed, i, k]), hand,
                           scans=scans if tool in scanned_tools else None, look=args.look,
                           max_hidden=args.max_hidden)
            key = f"{task} {tool}" + (" (scan)" if s.tool.meta.get("scanned") else "")
            got = rows.setdefault(key, [])
            if len(got) < args.samples:
                got.append((s.hidden_region, int(s.region_mask.sum())))
            if all(len(rows.get(f"{task} {tool}" + (" (scan)" if kd == "scan" else ""), []))
                   >= args.samples for kd in kinds):
                break
    print(f"exocentric images, {args.samples} per pair, seed {args.seed}, look {args.look}, "
          f"max hidden {args.max_hidden}; "
          f"{time.perf_counter() - t0:.0f} s\n")
    print("| task, tool | region hidden by the hand: median | mean | region px (median) |")
    print("| --- | --- | --- | --- |")
    for key, r in sorted(rows.items()):
        x = np.array(r, dtype=float)
        print(f"| {key} ({len(r)}) | {np.median(x[:, 0]):.0%} | {x[:, 0].mean():.0%} "
              f"| {np.median(x[:, 1]):.0f} |")


if __name__ == "__main__":
    main()
