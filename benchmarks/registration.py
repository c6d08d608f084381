"""Benchmark: registering a known tool's mesh to synthetic RGB-D scenes rendered with it
(:mod:`gaafdex_core.registration`), against the ground-truth pose.

``python benchmarks/registration.py [--scenes 40] [--seed 4343] [--scan YAML] [--window-px 2]
[--free-space-max 0.06] [--extra-starts 3] [--extra-mutual] [--no-coverage-trust]
[--no-ambiguity] [--json OUT]``

Scenes: ``render_scene_sample`` of the ``--scan``'s tool (default the scanned YCB drill; the
untextured light meshes of ``data/tools/`` are drawn in their YAML's colour) among 2–6
clutter objects, the real look and the RealSense-like depth noise, kept when the tool drawn
is the scan (the YAML's share); the tool's candidate is the one of ``gaafdex objects``
holding most of the GT heat, the others are the non-tools. Per scene: the fit on the tool's
candidate (rotation and translation error against the rendered pose, at the nearest of the
mesh's symmetric poses; fitness, RMSE, free-space violation, trusted, seconds) and on every
other candidate less than half on the tool (false trust: a piece of the tool split off is
not a non-tool); the share of the tool the candidate holds (visible); and for each task of
the tool, on the tool's candidate, whether the map's peak lands on the GT region: the heads'
map (``model``), the registered mesh's (``registered``), and their product (``fusion``: the
registered map times the heads' map over its maximum). Where a fit is ambiguous (a turned
pose fits as well: not trusted), the report is printed twice, without the ambiguity check
and with it: the search is the same, only the last check differs. Synthetic data only.

``python benchmarks/registration.py --lmo ../shared [--figure JPG]`` instead: the one real
RGB-D capture with the mesh of an object in it that the project may tune on —
``real_adapt``'s LM-O desk (Kinect depth) and the LINEMOD watering can's mesh
(``obj_000005.ply``, millimetres; no pose is shipped): the can's mesh registered to every
candidate of ``gaafdex objects`` with the checks before 2026-12-25 and now; the can's
candidate is the one whose box overlaps the annotated can's (``data/real/annotations.json``)
at IoU ≥ 0.5, every other is a non-tool.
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
from gaafdex_core.data.real import Box, load_real_annotations
from gaafdex_core.data.synth.render_samples import EgoSample, render_scene_sample
from gaafdex_core.data.synth.scanned import UNITS, ScannedPart, tool_frame
from gaafdex_core.evaluate_real import image_capture, iou
from gaafdex_core.geometry import transform_points
from gaafdex_core.known_tools import KnownTool, load_known_tool, read_mesh
from gaafdex_core.objects import Target, find_objects
from gaafdex_core.predict import Predictor
from gaafdex_core.registration import (
    EXTRA_MUTUAL,
    EXTRA_STARTS,
    FREE_SPACE_M,
    FREE_SPACE_WINDOW_PX,
    TRUST_FREE_SPACE,
    nearest_depth,
    region_heatmap,
    register_tool,
    rotation_error_deg,
    symmetries,
)

SCAN = Path(__file__).with_name("scans") / "ycb_035_power_drill.yaml"
ANNOTATIONS = Path(__file__).parents[1] / "data" / "real" / "annotations.json"
LMO_CAN_MESH = "real_adapt/sam6d_lmo_example/obj_000005.ply"


def peak_hit(heat: np.ndarray, region: np.ndarray) -> bool:
    v, u = np.unravel_index(int(np.argmax(heat)), heat.shape)
    return bool(region[v, u])


def scan_scenes(seed: int, count: int, scan: Path = SCAN
               ) -> list[tuple[int, RGBDCapture, EgoSample]]:
    """The first ``count`` cluttered real-look scenes of ``seed`` of the ``scan``'s tool
    drawn with the scan: (their index, the capture, the render)."""
    tool = load_known_tool(scan)
    out: list[tuple[int, RGBDCapture, EgoSample]] = []
    k = 0
    while len(out) < count:
        rng = np.random.default_rng([seed, k])
        k += 1
        cap, ego = render_scene_sample(tool.tool, tuple(tool.regions), rng,
                                       f"{tool.tool}_{seed}_{k}", clutter=(2, 6), look="real",
                                       scans=(str(scan),))
        if isinstance(ego.tool.parts[0], ScannedPart):
            out.append((k, cap, ego))
    return out


def pose_error(T_fit: np.ndarray, T_gt: np.ndarray, tool: KnownTool) -> tuple[float, float]:
    """(rotation degrees, translation metres) from the GT pose, at the nearest of the mesh's
    symmetric poses (a half-turned squeeze bottle is as right as the other)."""
    return min((rotation_error_deg(T_fit @ S, T_gt),
                float(np.linalg.norm((T_fit @ S)[:3, 3] - T_gt[:3, 3])))
               for S in symmetries(tool))


def run(scenes: int, seed: int, window_px: int = FREE_SPACE_WINDOW_PX,
        free_space_max: float = TRUST_FREE_SPACE, extra_starts: int = EXTRA_STARTS,
        scan: Path = SCAN, extra_mutual: bool = EXTRA_MUTUAL, coverage_trust: bool = True,
        ambiguity: bool = True) -> list[dict[str, Any]]:
    tool = load_known_tool(scan)
    tasks = tuple(tool.regions)
    pred = Predictor(choose_by="task")
    rows = []
    for k, cap, ego in scan_scenes(seed, scenes, scan):
        scene = find_objects(cap)
        cand = scene.holding_most(sum(ego.heatmaps[t] for t in tasks))
        row: dict[str, Any] = {"scene": k, "candidate": cand is not None}
        rows.append(row)
        if cand is None:
            continue
        T_gt = np.linalg.inv(ego.T_world_camera) @ ego.T_world_tool
        row["visible"] = float((cand.mask & ego.tool_mask).sum() / max(ego.tool_mask.sum(), 1))
        fit = register_tool(cap, cand.mask, tool, plane=scene.plane, window_px=window_px,
                           free_space_max=free_space_max, extra_starts=extra_starts,
                           extra_mutual=extra_mutual, coverage_trust=coverage_trust,
                           ambiguity=ambiguity)
        if fit is None:
            continue
        rot, trans = pose_error(fit.T_camera_tool, T_gt, tool)
        row.update(rotation_deg=rot, translation_m=trans,
                   fitness=fit.fitness, rmse_m=fit.rmse_m, free_space=fit.free_space,
                   below_plane=fit.below_plane, coverage=fit.coverage, seen=fit.seen,
                   trusted=fit.trusted, ambiguous=fit.ambiguous, seconds=fit.seconds)
        row["others"] = []
        for o in scene.objects:
            on_tool = float((o.mask & ego.tool_mask).sum() / max(o.mask.sum(), 1))
            if o.id == cand.id or on_tool >= 0.5:  # a piece of the tool is no non-tool
                continue
            f = register_tool(cap, o.mask, tool, plane=scene.plane, window_px=window_px,
                           free_space_max=free_space_max, extra_starts=extra_starts,
                           extra_mutual=extra_mutual, coverage_trust=coverage_trust,
                           ambiguity=ambiguity)
            if f is not None:
                row["others"].append({
                    "fitness": f.fitness, "rmse_m": f.rmse_m, "free_space": f.free_space,
                    "below_plane": f.below_plane, "trusted": f.trusted, "seconds": f.seconds,
                    "coverage": f.coverage, "seen": f.seen, "ambiguous": f.ambiguous,
                    "on_tool": on_tool,
                    "rotation_deg": pose_error(f.T_camera_tool, T_gt, tool)[0]})
        target = Target.of(cand)
        for task in tasks:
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


def lmo_can(shared: str | Path) -> tuple[RGBDCapture, KnownTool, Box]:
    """The LM-O desk of ``real_adapt`` as a capture, the LINEMOD can's mesh as a known tool
    (no regions: only its fit is measured) and the annotated can's box."""
    image = next(i for i in load_real_annotations(ANNOTATIONS, shared) if i.source == "lmo")
    path = Path(shared) / LMO_CAN_MESH
    v, triangles = read_mesh(path, path)
    v = v * UNITS["mm"]
    can = KnownTool("lmo_watering_can", "watering can", transform_points(tool_frame(v), v),
                    triangles, {}, path)
    box = next(b for name, b in image.others if name == "watering can")
    return image_capture(image, shared), can, box


#: the checks before 2026-12-25 (free-space window, threshold, extra starts) and now
FREE_SPACE_CHECKS = ((0, 0.1, 0), (FREE_SPACE_WINDOW_PX, TRUST_FREE_SPACE, EXTRA_STARTS))


def lmo(shared: str | Path, figure: str | None = None) -> None:
    cap, can, can_box = lmo_can(shared)
    scene = find_objects(cap)
    print(f"LM-O desk: {len(scene.objects)} candidates\n")
    print("| window / free-space threshold / extra starts | the can's fit: fitness / RMSE / "
          "free space / trusted | non-tools trusted |\n| --- | --- | --- |")
    fit = None
    for w, most, extra in FREE_SPACE_CHECKS:
        cells, false = "no candidate", 0
        for o in scene.objects:
            f = register_tool(cap, o.mask, can, plane=scene.plane, window_px=w,
                              free_space_max=most, extra_starts=extra)
            if iou(o.box, can_box) >= 0.5:
                fit = f
                cells = "—" if f is None else (f"{f.fitness:.2f} / {1000 * f.rmse_m:.1f} mm / "
                                               f"{f.free_space:.3f} / {f.trusted}")
            elif f is not None and f.trusted:
                false += 1
        print(f"| {w} px / {most} / {extra} | {cells} | {false}/{len(scene.objects) - 1} |")
    if figure and fit is not None:
        write_free_space_figure(cap, can, fit.T_camera_tool, can_box, figure)


def write_free_space_figure(cap: RGBDCapture, tool: KnownTool, T: np.ndarray, box: Box,
                            path: str) -> None:
    """The fit's camera-facing mesh points over the colour, around ``box``: red where the
    depth sees through them at the pixel's own depth (left) and within the window (right),
    green elsewhere; the plain colour between."""
    import cv2

    pts, normals = tool.surface(6000)
    p = transform_points(T, pts)
    facing = np.einsum("ij,ij->i", normals @ T[:3, :3].T, -p) > 0
    k = cap.intrinsics
    u = np.round(p[facing, 0] * k.fx / p[facing, 2] + k.cx).astype(int)
    v = np.round(p[facing, 1] * k.fy / p[facing, 2] + k.cy).astype(int)
    z = p[facing, 2]
    m = 25
    x0, y0 = max(box[0] - m, 0), max(box[1] - m, 0)
    x1, y1 = min(box[2] + m, cap.width), min(box[3] + m, cap.height)
    panels = []
    for w in (0, None, FREE_SPACE_WINDOW_PX):
        img = cap.color.copy()
        if w is not None:
            d = nearest_depth(cap.depth_m, w)[v, u]
            seen = np.isfinite(d)
            bad = seen & (z < d - FREE_SPACE_M)
            img[v[seen & ~bad], u[seen & ~bad]] = (0, 200, 0)
            img[v[bad], u[bad]] = (255, 0, 0)
        panels.append(cv2.resize(img[y0:y1, x0:x1], None, fx=3, fy=3,
                                 interpolation=cv2.INTER_NEAREST))
    cv2.imwrite(path, cv2.cvtColor(np.hstack(panels), cv2.COLOR_RGB2BGR),
                [cv2.IMWRITE_JPEG_QUALITY, 90])
    print(f"\nwrote {path}")


def registration_choice(row: dict[str, Any]) -> bool | None:
    """What ``--tools`` chooses in a scene, the candidate with the best trusted fit: True the
    tool's, False another, None no trusted fit."""
    fits = [(o["fitness"], False) for o in row["others"] if o["trusted"]]
    if row["trusted"]:
        fits.append((row["fitness"], True))
    return max(fits, default=(0.0, None))[1]


def without_ambiguity(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows as the check before 2026-12-25 would have them: an ambiguous fit trusted
    (the search is the same; only the last check differs)."""
    def plain(f: dict[str, Any]) -> dict[str, Any]:
        return dict(f, trusted=f["trusted"] or f.get("ambiguous", False), ambiguous=False)
    return [dict(plain(r), others=[plain(o) for o in r["others"]]) if "others" in r else r
            for r in rows]


def report(rows: list[dict[str, Any]], tasks: tuple[str, ...]) -> None:
    if any(r.get("ambiguous") or any(o["ambiguous"] for o in r.get("others", ()))
           for r in rows):
        print("\n## without the ambiguity check (the same fits)")
        report(without_ambiguity(rows), tasks)
        print("\n## with the ambiguity check")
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
    print(f"| trusted but wrong (> 10° or > 2 cm) | {len(wrong)}/{len(trusted)} |")
    chosen = [registration_choice(r) for r in fitted]
    print(f"| the best trusted fit on the tool / on another object / none | "
          f"{chosen.count(True)} / {chosen.count(False)} / {chosen.count(None)} of "
          f"{len(fitted)} |\n")
    print("| contact on the region (trusted scenes) | " + " | ".join(tasks) + " |\n| --- |"
          + " --- |" * len(tasks))
    for source in ("model", "registered", "fusion"):
        cells = [f"{sum(r[t][source] for r in trusted)}/{len(trusted)}" for t in tasks]
        print(f"| {source} | " + " | ".join(cells) + " |")
    print("\nfree-space violation: the tool's fits "
          f"{np.percentile([r['free_space'] for r in fitted], [50, 90, 100]).round(2)} "
          "(median, 90th, max); the non-tools' "
          f"{np.percentile([o['free_space'] for o in others], [0, 10, 50]).round(2)} "
          "(min, 10th, median)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--scan", default=str(SCAN), help="the known tool's YAML (default the "
                    "scanned drill; data/tools/'s meshes are drawn in their colour)")
    ap.add_argument("--seed", type=int, default=4343)
    ap.add_argument("--window-px", type=int, default=FREE_SPACE_WINDOW_PX,
                    help="the free-space check's window (0: the pixel's own depth)")
    ap.add_argument("--free-space-max", type=float, default=TRUST_FREE_SPACE,
                    help="the free-space share a trusted fit may have")
    ap.add_argument("--extra-starts", type=int, default=EXTRA_STARTS,
                    help="more RANSAC starts while a well-matching fit is not trusted")
    ap.add_argument("--extra-mutual", action="store_true", default=EXTRA_MUTUAL,
                    help="the extra starts keep RANSAC's mutual filter (as before 12-25)")
    ap.add_argument("--no-coverage-trust", dest="coverage_trust", action="store_false",
                    help="a fit below the fitness threshold is never trusted (before 12-25)")
    ap.add_argument("--no-ambiguity", dest="ambiguity", action="store_false",
                    help="no check that a turned pose fits as well (before 12-25)")
    ap.add_argument("--json")
    ap.add_argument("--lmo", metavar="SHARED", help="instead: the real LM-O desk's can "
                    "(real_adapt), with the checks before the edge window and now")
    ap.add_argument("--figure", help="with --lmo: the can's fit's free space drawn here")
    args = ap.parse_args()
    t0 = time.perf_counter()
    if args.lmo:
        lmo(args.lmo, args.figure)
        return
    rows = run(args.scenes, args.seed, args.window_px, args.free_space_max,
               args.extra_starts, Path(args.scan), args.extra_mutual, args.coverage_trust,
               args.ambiguity)
    report(rows, tuple(load_known_tool(args.scan).regions))
    print(f"\n{(time.perf_counter() - t0) / 60:.1f} min")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
