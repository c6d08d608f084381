"""Benchmark: registering the known drill's mesh to synthetic RGB-D scenes rendered with it
(:mod:`gaafdex_core.registration`), against the ground-truth pose.

``python benchmarks/registration.py [--scenes 40] [--seed 4343] [--json OUT]``

Scenes: ``render_scene_sample`` of the drill among 2–6 clutter objects, the real look and
the RealSense-like depth noise, kept when the drill drawn is the scan (the YAML's share);
the tool's candidate is the one of ``gaafdex objects`` holding most of the GT heat, the
others are the non-tools. Per scene: the fit on the tool's candidate (rotation and
translation error against the rendered pose, fitness, RMSE, free-space violation, trusted,
seconds) and on every other candidate less than half on the drill (false trust: a piece
of the drill split off is not a non-tool); the share of the tool the candidate
holds (visible); and for press and hold, with the tool's candidate and ``--tool drill``,
whether the contact of ``gaafdex predict`` lands on the GT region: the heads' map
(``model``), the registered mesh's (``registered``), and their product (``fusion``: the
registered map times the heads' map over its maximum). Synthetic data only.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.data.synth.render_samples import EgoSample, render_scene_sample
from gaafdex_core.data.synth.scanned import ScannedPart
from gaafdex_core.known_tools import load_known_tool
from gaafdex_core.objects import Target, find_objects
from gaafdex_core.predict import Predictor
from gaafdex_core.registration import (
    TRUST_FREE_SPACE,
    region_heatmap,
    register_tool,
    rotation_error_deg,
)

SCAN = Path(__file__).with_name("scans") / "ycb_035_power_drill.yaml"
TASKS = ("press", "hold")


def peak_hit(heat: np.ndarray, region: np.ndarray) -> bool:
    v, u = np.unravel_index(int(np.argmax(heat)), heat.shape)
    return bool(region[v, u])


def scan_scenes(seed: int, count: int) -> list[tuple[int, RGBDCapture, EgoSample]]:
    """The first ``count`` cluttered real-look drill scenes of ``seed`` drawn with the scan:
    (their index, the capture, the render)."""
    out: list[tuple[int, RGBDCapture, EgoSample]] = []
    k = 0
    while len(out) < count:
        rng = np.random.default_rng([seed, k])
        k += 1
        cap, ego = render_scene_sample("drill", TASKS, rng, f"drill_{seed}_{k}",
                                       clutter=(2, 6), look="real", scans=(str(SCAN),))
        if isinstance(ego.tool.parts[0], ScannedPart):
            out.append((k, cap, ego))
    return out


def run(scenes: int, seed: int) -> list[dict[str, Any]]:
    tool = load_known_tool(SCAN)
    pred = Predictor(choose_by="task")
    rows = []
    for k, cap, ego in scan_scenes(seed, scenes):
        scene = find_objects(cap)
        cand = scene.holding_most(sum(ego.heatmaps[t] for t in TASKS))
        row: dict[str, Any] = {"scene": k, "candidate": cand is not None}
        rows.append(row)
        if cand is None:
            continue
        T_gt = np.linalg.inv(ego.T_world_camera) @ ego.T_world_tool
        row["visible"] = float((cand.mask & ego.tool_mask).sum() / max(ego.tool_mask.sum(), 1))
        fit = register_tool(cap, cand.mask, tool, plane=scene.plane)
        if fit is None:
            continue
        row.update(rotation_deg=rotation_error_deg(fit.T_camera_tool, T_gt),
                   translation_m=float(np.linalg.norm(fit.T_camera_tool[:3, 3] - T_gt[:3, 3])),
                   fitness=fit.fitness, rmse_m=fit.rmse_m, free_space=fit.free_space,
                   below_plane=fit.below_plane,
                   trusted=fit.trusted, seconds=fit.seconds)
        row["others"] = []
        for o in scene.objects:
            on_tool = float((o.mask & ego.tool_mask).sum() / max(o.mask.sum(), 1))
            if o.id == cand.id or on_tool >= 0.5:  # a piece of the drill is no non-tool
                continue
            f = register_tool(cap, o.mask, tool, plane=scene.plane)
            if f is not None:
                row["others"].append({
                    "fitness": f.fitness, "rmse_m": f.rmse_m, "free_space": f.free_space,
                    "below_plane": f.below_plane, "trusted": f.trusted, "seconds": f.seconds,
                    "on_tool": on_tool,
                    "rotation_deg": rotation_error_deg(f.T_camera_tool, T_gt)})
        target = Target.of(cand)
        for task in TASKS:
            region = ego.region_masks[task]
            m = pred.target_maps(cap, task, [target])[0]["fine"]
            reg = region_heatmap(cap, tool, task, fit.T_camera_tool)
            reg = np.where(target.mask, reg, 0)
            fusion = reg * (m / max(float(m.max()), 1e-8))
            row[task] = {"model": peak_hit(m, region),
                         "registered": bool(reg.any()) and peak_hit(reg, region),
                         "fusion": bool(fusion.any()) and peak_hit(fusion, region)}
        print(f"scene {k}: rot {row['rotation_deg']:.1f}° trans "
              f"{100 * row['translation_m']:.1f} cm fitness {fit.fitness:.2f} free "
              f"{fit.free_space:.2f} trusted {fit.trusted} ({fit.seconds:.2f} s); others "
              f"trusted {sum(o['trusted'] for o in row['others'])}/{len(row['others'])}",
              flush=True)
    return rows


def report(rows: list[dict[str, Any]]) -> None:
    fitted = [r for r in rows if "rotation_deg" in r]
    seen = [r for r in fitted if r["visible"] >= 0.3]
    trusted = [r for r in fitted if r["trusted"]]
    others = [o for r in fitted for o in r["others"]]
    times = [r["seconds"] for r in fitted] + [o["seconds"] for o in others]
    print(f"\nscenes {len(rows)}, the tool a candidate in {sum(r['candidate'] for r in rows)}, "
          f"fitted {len(fitted)}; ≥ 30 % of the tool visible in {len(seen)}\n")
    print("| measure | value |\n| --- | --- |")
    print(f"| median rotation error (trusted) | "
          f"{statistics.median([r['rotation_deg'] for r in trusted]):.2f}° |")
    print(f"| median translation error (trusted) | "
          f"{100 * statistics.median([r['translation_m'] for r in trusted]):.2f} cm |")
    print(f"| trusted, ≥ 30 % visible | {sum(r['trusted'] for r in seen)}/{len(seen)} |")
    print(f"| false trust on non-tool candidates | {sum(o['trusted'] for o in others)}/"
          f"{len(others)} |")
    print(f"| median seconds per candidate | {statistics.median(times):.2f} |")
    wrong = [r for r in trusted if r["rotation_deg"] > 10 or r["translation_m"] > 0.02]
    print(f"| trusted but wrong (> 10° or > 2 cm) | {len(wrong)}/{len(trusted)} |\n")
    print("| contact on the region (trusted scenes) | press | hold |\n| --- | --- | --- |")
    for source in ("model", "registered", "fusion"):
        cells = [f"{sum(r[t][source] for r in trusted)}/{len(trusted)}" for t in TASKS]
        print(f"| {source} | " + " | ".join(cells) + " |")
    print("\nfree-space violation: the tool's fits "
          f"{np.percentile([r['free_space'] for r in fitted], [50, 90, 100]).round(2)} "
          "(median, 90th, max); the non-tools' "
          f"{np.percentile([o['free_space'] for o in others], [0, 10, 50]).round(2)} "
          f"(min, 10th, median); the threshold {TRUST_FREE_SPACE}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--seed", type=int, default=4343)
    ap.add_argument("--json")
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows = run(args.scenes, args.seed)
    report(rows)
    print(f"\n{(time.perf_counter() - t0) / 60:.1f} min")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
