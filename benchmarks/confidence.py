"""The proposals' confidence, measured (issue 35): fitted, calibrated, and whether reviewing
the most doubtful first pays.

    python benchmarks/confidence.py [--work DIR] [--shared ../shared] [--mode calibrate queue]
                                    [--ship]

``calibrate``: the demo's proposals on fresh synthetic RGB-D scenes (clutter, the real look),
as the app makes them (the object chosen by the model, with no tool and with the capture's
tool), each judged as the scripted operator judges it (accepted without correction: the
gesture is the pair's and the contact on the GT part, gesture-right and GT heat ≥ 0.3), and
the real validation's rows (data/real/annotations.json, box and tool-named modes: the
contact on the region, the gesture the pair's). Fitted on the fit scenes + the real rows;
scored on other scenes: ECE and the reliability table, the AUROC of 1 − confidence for "the
contact is off the functional region". On the real validation the AUROC is leave one source
out (the calibration fitted without that source), on the synthetic-only checkpoint's maps
(the shipped demo was fine-tuned on these images: its figure is given too, marked
in-sample). The real rows' second opinion (the part memory, ``maps_agree``) is leave one
source out too: each source's rows compared with a memory of the other sources' annotations.
Every calibration is also fitted without ``maps_agree`` (``without_maps_agree``: what the
part adds). ``--ship`` writes the calibration fitted on everything beside the demo
checkpoint (``gaafdex_demo.confidence.json``).

``queue``: a pool of scenes, proposed and scored; a budget of K reviews (K = 10, 20, 50)
spent in doubt-first, folder, random or useful-first order (the doubt × the share of the
pool's proposals of the same task and gesture) by the scripted operator (a wrong proposal is
corrected, a right one accepted: every reviewed one is a record), the demo fine-tuned on
the export (weak synthetic data beside it, benchmarks/real_loop.py's recipe), scored on the
held-out scenes: the share of proposals the operator would accept, and the mean GT heat at
the contact. Three seeds for the random order (and three fine-tune seeds for the others).
``--control`` adds K = 0: the same fine-tune on the weak set alone, no review (what the
recipe does by itself); ``--lr`` sets the fine-tunes' learning rate (2e-4, the demo's).
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from gaafdex_core.capture import import_capture
from gaafdex_core.confidence import (
    PARTS,
    Calibration,
    auroc,
    calibration_path,
    expected_calibration_error,
    fit_calibration,
)
from gaafdex_core.data.real import load_real_annotations, real_memory
from gaafdex_core.data.synth.dataset import generate_scenes
from gaafdex_core.data.synth.part_crops import SHIPPED_PER_PAIR, synthetic_part_crops
from gaafdex_core.evaluate_real import QUESTION, distinct, evaluate_images
from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT
from gaafdex_core.objects import objects_or_none
from gaafdex_core.predict import Predictor
from gaafdex_core.taxonomy import gesture_for

ANNOTATIONS = Path(__file__).parents[1] / "data" / "real" / "annotations.json"
ON_PART = 0.3  # the scripted operator's (gaafdex_app.scripted.ON_PART)
FIT_SEED, TEST_SEED, POOL_SEED, HELD_SEED = 5100, 5200, 5300, 5400
BUDGETS = (20, 10, 50)  # K = 20 first: the acceptance's, with several seeds
HEADLINE_K = 20
ORDERS = ("doubt-first", "folder", "random", "useful-first")


def scenes(work: Path, seed: int, repeats: int) -> list[Path]:
    """Fresh synthetic scenes (made once per seed): clutter 2–5, the real look."""
    out = work / f"scenes_{seed}"
    if not (out / ".done").exists():
        generate_scenes(out, seed=seed, repeats=repeats, clutter=(2, 5), look="real")
        (out / ".done").write_text("")
    return sorted(p for p in out.iterdir() if p.is_dir())


_OBJECTS: dict[Path, Any] = {}  # each scene's candidates, found once (they need no model)


def synthetic_rows(predictor: Predictor, folders: list[Path], *, tools: bool = True
                   ) -> list[dict[str, Any]]:
    """One row per scene × task × (no tool, the capture's tool): the parts, the outcome."""
    from gaafdex_core.io import read_heatmap

    rows = []
    for f in folders:
        cap = import_capture(f)
        if f not in _OBJECTS:
            _OBJECTS[f] = objects_or_none(cap)
        objs = _OBJECTS[f]
        for gt_file in sorted(f.glob("gt_*.png")):
            task = gt_file.stem[3:]
            gt = read_heatmap(gt_file)
            for tool in (None, cap.tool) if tools else (None,):
                proposal, _ = predictor.predict(cap, task, objects=objs, tool=tool)
                u, v = proposal.grasp.contact_pixel
                assert proposal.confidence is not None
                rows.append({
                    "scene": f.name, "task": task, "tool": tool,
                    "parts": proposal.confidence["parts"],
                    "contact_ok": bool(gt[v, u] >= ON_PART), "gt_at_contact": float(gt[v, u]),
                    "gesture_ok": proposal.grasp.gesture_id == gesture_for(task, cap.tool),
                    "gesture": proposal.grasp.gesture_id})
    for r in rows:
        r["accepted"] = r["contact_ok"] and r["gesture_ok"]
    return rows


def real_rows(predictor: Predictor, shared: Path) -> list[dict[str, Any]]:
    """The real validation's rows in both modes (box: the model's own gesture, each instance;
    tool named: the object chosen, the gesture the tool's, once per image × tool × task)."""
    from real_loop import SCAN

    images = load_real_annotations(ANNOTATIONS, shared)
    rows, own = [], predictor.opinion
    synthetic = synthetic_part_crops(SHIPPED_PER_PAIR, scans=(SCAN,))  # as the shipped memory
    for source in sorted({im.source for im in images}):  # the memory without the source
        others = [im for im in images if im.source != source]
        predictor.opinion = real_memory(others, shared, predictor.backbone,
                                        predictor.checkpoint.backbone, synthetic=synthetic)
        rows += evaluate_images(predictor, [im for im in images if im.source == source], shared)
    predictor.opinion = own
    def base(r: dict[str, Any]) -> dict[str, Any]:
        return {"source": r["source"], "tool": r["tool"], "task": r["task"]}
    out = [dict(base(r), mode="box", parts=r["box_parts"], contact_ok=r["box_hit"],
                gesture_ok=r["gesture_ok"], accepted=r["box_hit"] and r["gesture_ok"])
           for r in rows]
    out += [dict(base(r), mode="named", parts=r["named_parts"], contact_ok=r["named_hit"],
                 gesture_ok=True, accepted=r["named_hit"])
            for r in distinct(rows, QUESTION) if r["candidates"] > 1]
    return out


def cached(path: Path, make: Any) -> Any:
    """``make()`` once, kept as JSON at ``path``."""
    if path.exists():
        return json.loads(path.read_text())
    value = make()
    path.write_text(json.dumps(value))
    return value


def fit(rows: list[dict[str, Any]], note: str, without: tuple[str, ...] = ()) -> Calibration:
    """The calibration fitted on rows (the parts ``without`` left out)."""
    return fit_calibration([r["parts"] for r in rows], [r["contact_ok"] for r in rows],
                           [r["gesture_ok"] for r in rows], fitted_on=note, without=without)


def scores(cal: Calibration, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """ECE, its table, the AUROC of the contact's probability for contact misses and of the
    confidence for any correction."""
    p = [cal.probability(r["parts"]) for r in rows]
    pc = [cal.contact.probability(r["parts"]) for r in rows]
    ece, table = expected_calibration_error(p, [r["accepted"] for r in rows])
    return {"n": len(rows), "accepted": float(np.mean([r["accepted"] for r in rows])),
            "ECE": ece, "reliability": table,
            "AUROC_contact_miss": auroc([1 - x for x in pc],
                                        [not r["contact_ok"] for r in rows]),
            "AUROC_corrected": auroc([1 - x for x in p], [not r["accepted"] for r in rows])}


def loso(cal_rows: list[dict[str, Any]], real: list[dict[str, Any]],
         without: tuple[str, ...] = ()) -> dict[str, Any]:
    """Real AUROC with each source scored by a calibration fitted without it."""
    probs, contact, misses, corrected = [], [], [], []
    for source in sorted({r["source"] for r in real}):
        held = [r for r in real if r["source"] == source]
        cal = fit(cal_rows + [r for r in real if r["source"] != source], f"without {source}",
                  without)
        probs += [cal.probability(r["parts"]) for r in held]
        contact += [cal.contact.probability(r["parts"]) for r in held]
        misses += [not r["contact_ok"] for r in held]
        corrected += [not r["accepted"] for r in held]
    ece, _ = expected_calibration_error(probs, [not c for c in corrected])
    return {"n": len(probs), "AUROC_contact_miss": auroc([1 - x for x in contact], misses),
            "AUROC_corrected": auroc([1 - x for x in probs], corrected), "ECE": ece}


def cross_validated(rows: list[dict[str, Any]], real: list[dict[str, Any]], folds: int = 5
                    ) -> dict[str, Any]:
    """The synthetic rows scored in ``folds`` folds by scene, each by a calibration fitted
    on the other folds and the real rows: ECE, its table and the AUROCs, pooled."""
    scene_ids = sorted({r["scene"] for r in rows})
    probs, contact = {}, {}
    for f in range(folds):
        held = set(scene_ids[f::folds])
        cal = fit([r for r in rows if r["scene"] not in held] + real, f"fold {f}")
        for i, r in enumerate(rows):
            if r["scene"] in held:
                probs[i], contact[i] = (cal.probability(r["parts"]),
                                        cal.contact.probability(r["parts"]))
    order = sorted(probs)
    ece, table = expected_calibration_error([probs[i] for i in order],
                                            [rows[i]["accepted"] for i in order])
    return {"n": len(order), "ECE": ece, "reliability": table,
            "AUROC_contact_miss": auroc([1 - contact[i] for i in order],
                                        [not rows[i]["contact_ok"] for i in order]),
            "AUROC_corrected": auroc([1 - probs[i] for i in order],
                                     [not rows[i]["accepted"] for i in order])}


def calibrate(args: argparse.Namespace) -> dict[str, Any]:
    """The ``calibrate`` mode (module docstring)."""
    work = args.work
    demo = Predictor(DEMO_CHECKPOINT)
    fit_rows = cached(work / "rows_fit.json", lambda: synthetic_rows(
        demo, scenes(work, FIT_SEED, args.repeats)))
    test_rows = cached(work / "rows_test.json", lambda: synthetic_rows(
        demo, scenes(work, TEST_SEED, args.repeats)))
    real = cached(work / "rows_real.json", lambda: real_rows(demo, args.shared))
    held_model = args.synthetic_checkpoint
    real_held = cached(work / "rows_real_synthetic_only.json", lambda: real_rows(
        Predictor(held_model, choose_by="task"), args.shared)) if held_model else None
    cal = fit(fit_rows + real, f"synthetic scenes seed {FIT_SEED} ({len(fit_rows)} proposals)"
              f" + the real validation ({len(real)} rows)")
    tagged = ([dict(r, scene=f"{FIT_SEED}/{r['scene']}") for r in fit_rows]
              + [dict(r, scene=f"{TEST_SEED}/{r['scene']}") for r in test_rows])
    out: dict[str, Any] = {
        "synthetic_test": scores(cal, test_rows),
        "synthetic_5fold_both_seeds": cross_validated(tagged, real),
        "synthetic_test_synthetic_fit_only": scores(fit(fit_rows, "synthetic"), test_rows),
        "real_loso_in_sample_maps": loso(fit_rows, real),
        "weights": {"contact": dict(zip(PARTS, cal.contact.weights.round(3).tolist(), strict=True)),
                "gesture": dict(zip(PARTS, cal.gesture.weights.round(3).tolist(), strict=True))}}
    if real_held is not None:
        out["real_loso_held_out_maps"] = loso(fit_rows, real_held)
    drop = ("maps_agree",)
    out["without_maps_agree"] = {
        "synthetic_test": scores(fit(fit_rows + real, "without maps_agree", drop), test_rows),
        "real_loso_in_sample_maps": loso(fit_rows, real, drop),
        **({"real_loso_held_out_maps": loso(fit_rows, real_held, drop)}
           if real_held is not None else {})}
    for name, rows in (("synthetic_test", test_rows), ("real_in_sample_maps", real),
                       ("real_held_out_maps", real_held or [])):  # the part alone
        have = [r for r in rows if r["parts"].get("maps_agree") is not None]
        out.setdefault("maps_agree_alone", {})[name] = {
            "n": len(have), "AUROC_contact_miss": auroc(
                [1 - r["parts"]["maps_agree"] for r in have],
                [not r["contact_ok"] for r in have])}
    if args.ship:
        final = fit(fit_rows + test_rows + real,
                    f"synthetic scenes seeds {FIT_SEED}, {TEST_SEED} "
                    f"({len(fit_rows) + len(test_rows)} proposals) + the real validation "
                    f"({len(real)} rows)")
        final.save(calibration_path(DEMO_CHECKPOINT))
        out["shipped"] = str(calibration_path(DEMO_CHECKPOINT))
    return out


def queue(args: argparse.Namespace) -> dict[str, Any]:
    """The ``queue`` mode (module docstring)."""
    from real_loop import fine_tune_export, weak_data

    from gaafdex_app.predictions import AUTO, PredictionCache
    from gaafdex_app.scripted import scripted_review
    from gaafdex_core.confidence import load_calibration
    from gaafdex_core.export import export
    from gaafdex_core.records import ReviewStore

    work = args.work
    pool = scenes(work, POOL_SEED, args.repeats)
    test = scenes(work, HELD_SEED, args.held_repeats)
    demo = Predictor(DEMO_CHECKPOINT)
    pool_rows = cached(work / "rows_pool.json", lambda: synthetic_rows(demo, pool, tools=False))
    weak = weak_data(work, args.weak_per_pair)
    cal = load_calibration(args.calibration) if args.calibration else demo.calibration
    assert cal is not None, "a calibration: --calibration FILE, or the demo's (--ship)"
    doubt = {(r["scene"], r["task"]): cal.probability(r["parts"]) for r in pool_rows}
    folder_order = [(r["scene"], r["task"]) for r in pool_rows]
    # useful-first: the doubt times how common the proposal's kind (task, gesture) is in the
    # pool (information density: a correction of a common case moves more proposals)
    kinds = [(r["task"], r.get("gesture")) for r in pool_rows]
    share = Counter(kinds)
    useful = {p: (1 - doubt[p]) * share[kind] / len(kinds)
              for p, kind in zip(folder_order, kinds, strict=True)}

    def held_out(checkpoint: Path | None) -> dict[str, float]:
        pred = Predictor(DEMO_CHECKPOINT) if checkpoint is None else Predictor(checkpoint)
        rows = synthetic_rows(pred, test, tools=False)
        return {"accepted": float(np.mean([r["accepted"] for r in rows])),
                "contact_ok": float(np.mean([r["contact_ok"] for r in rows])),
                "gt_at_contact": float(np.mean([r["gt_at_contact"] for r in rows]))}

    results: dict[str, Any] = {"before": cached(work / "queue_before.json",
                                                lambda: held_out(None))}
    arms = [(0, "control", seed) for seed in range(args.seeds) if args.control]
    arms += [(k, order, seed) for k in args.budgets for order in ORDERS
             for seed in range(args.seeds if k == HEADLINE_K else 1)]
    for k, order, seed in arms:
        name = f"K{k}_{order}_{seed}"
        done = work / f"queue_{name}.json"
        if done.exists():
            results[name] = json.loads(done.read_text())
            continue
        t0 = time.time()
        corrected, seen, export_dir = 0, 0, None
        if order != "control":  # the control: the weak set alone, no review
            if order == "doubt-first":
                pairs = sorted(folder_order, key=lambda p: doubt[p])[:k]
            elif order == "useful-first":
                pairs = sorted(folder_order, key=lambda p: -useful[p])[:k]
            elif order == "folder":
                pairs = folder_order[:k]
            else:
                pairs = random.Random(seed).sample(folder_order, k)
            review = work / f"review_{name}"
            op = scripted_review(work / f"scenes_{POOL_SEED}", review, PredictionCache(demo),
                                 only=set(pairs), accept_right=True, choose_tool=True,
                                 default_choice=AUTO)
            export(ReviewStore(review))
            corrected, seen, export_dir = len(op.corrected), op.seen, review / "export"
        tuned = fine_tune_export(export_dir, work / f"run_{name}", weak, epochs=args.epochs,
                                 lr=args.lr, weight=1.0, seed=seed)
        res = dict(held_out(tuned), corrected=corrected, reviewed=seen,
                   seconds=round(time.time() - t0, 1))
        done.write_text(json.dumps(res))
        results[name] = res
        print(name, res, flush=True)
    return results


def summary(results: dict[str, Any]) -> str:
    """The queue table: per K and order, the mean ± spread of the held-out gain."""
    before, heat0 = results["before"]["accepted"], results["before"]["gt_at_contact"]
    by: dict[tuple[int, str], list[dict[str, Any]]] = defaultdict(list)
    for name, r in results.items():
        if name != "before":
            k, order, _ = name.split("_")
            by[int(k[1:]), order].append(r)
    lines = [f"held out before: accepted {before:.3f}, GT heat at the contact {heat0:.3f}", "",
             "| K | order | corrected of K | accepted after | gain (mean ± sd) "
             "| GT heat gain (mean ± sd) |", "| --- | --- | --- | --- | --- | --- |"]
    for (k, order), rs in sorted(by.items()):
        gains = [r["accepted"] - before for r in rs]
        heat = [r["gt_at_contact"] - heat0 for r in rs]
        lines.append(f"| {k} | {order} | {np.mean([r['corrected'] for r in rs]):.1f} | "
                     f"{np.mean([r['accepted'] for r in rs]):.3f} | "
                     f"{np.mean(gains):+.3f} ± {np.std(gains):.3f} (n={len(rs)}) | "
                     f"{np.mean(heat):+.3f} ± {np.std(heat):.3f} |")
    return "\n".join(lines)


def plot(work: Path, out: Path) -> None:
    """The reliability diagram (synthetic held-out scenes) and the queue's held-out gains per
    K and order, side by side, as a PNG (only the one the work folder has results of)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cal_file, queue_file = work / "calibrate.json", work / "queue.json"
    panels = int(cal_file.exists()) + int(queue_file.exists())
    assert panels, f"{work} holds neither calibrate.json nor queue.json"
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels, 4), squeeze=False)
    axes = list(axes[0]) if panels == 2 else [axes[0][0]] * 2  # one panel: both draw on it
    if cal_file.exists():
        res = json.loads(cal_file.read_text())["synthetic_test"]
        rows = res["reliability"]
        ax = axes[0]
        ax.plot([0, 1], [0, 1], "k--", lw=1)
        ax.plot([r["mean_probability"] for r in rows], [r["observed"] for r in rows], "o-")
        for r in rows:
            ax.annotate(str(r["n"]), (r["mean_probability"], r["observed"]), fontsize=7,
                        xytext=(3, -9), textcoords="offset points")
        ax.set(xlabel="confidence (mean in bin)", ylabel="accepted without correction",
               title=f"synthetic held out: ECE {res['ECE']:.3f}, n = {res['n']}",
               xlim=(0, 1), ylim=(0, 1))
    if queue_file.exists():
        results = json.loads(queue_file.read_text())
        before = results["before"]["gt_at_contact"]
        by: dict[tuple[int, str], list[float]] = defaultdict(list)
        for name, r in results.items():
            if name != "before":
                k, order, _ = name.split("_")
                by[int(k[1:]), order].append(r["gt_at_contact"] - before)
        ks = sorted({k for k, _ in by})
        ax = axes[1]
        orders = [o for o in (*ORDERS, "control") if any(key[1] == o for key in by)]
        width = 0.8 / len(orders)
        for j, order in enumerate(orders):
            means = [np.mean(by.get((k, order), [np.nan])) for k in ks]
            sds = [np.std(by.get((k, order), [np.nan])) for k in ks]
            ax.bar(np.arange(len(ks)) + (j - (len(orders) - 1) / 2) * width, means, width,
                   yerr=sds, label=order if order != "control" else "control (weak set alone)")
        ax.axhline(0, color="k", lw=0.8)
        ax.set(xticks=range(len(ks)), xticklabels=[f"K = {k}" for k in ks],
               ylabel="held-out GT heat at the contact, gain",
               title="a review budget of K, fine-tuned on its records")
        ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def main() -> None:
    """The command line of the module docstring."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/gaafdex_confidence"))
    ap.add_argument("--shared", type=Path, default=Path(__file__).parents[2] / "shared")
    ap.add_argument("--mode", nargs="+", default=["calibrate"], choices=["calibrate", "queue"])
    ap.add_argument("--repeats", type=int, default=20, help="renders of each scene per seed")
    ap.add_argument("--synthetic-checkpoint", type=Path,
                    help="a checkpoint never trained on the real images (the held-out AUROC)")
    ap.add_argument("--ship", action="store_true", help="write the demo's calibration")
    ap.add_argument("--plot", type=Path, help="write the reliability and queue plot (PNG)")
    ap.add_argument("--budgets", type=int, nargs="+", default=list(BUDGETS))
    ap.add_argument("--seeds", type=int, default=3,
                    help=f"seeds of K = {HEADLINE_K} (the other budgets: one)")
    ap.add_argument("--held-repeats", type=int, default=3,
                    help="renders of each scene held out to score the fine-tunes")
    ap.add_argument("--calibration", type=Path,
                    help="the calibration that orders the queue (default: the demo's)")
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--lr", type=float, default=2e-4, help="the fine-tunes' learning rate")
    ap.add_argument("--control", action="store_true",
                    help="also fine-tune on the weak set alone (K = 0: the recipe's own effect)")
    ap.add_argument("--weak-per-pair", type=int, default=4)
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    if args.plot:
        plot(args.work, args.plot)
        return
    for mode in args.mode:
        res = calibrate(args) if mode == "calibrate" else queue(args)
        (args.work / f"{mode}.json").write_text(json.dumps(res, indent=1))
        if mode == "calibrate":
            print(json.dumps({k: v for k, v in res.items()}, indent=1))
        else:
            print(summary(res))


if __name__ == "__main__":
    main()
