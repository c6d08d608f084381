"""Benchmark: learning from the real images — a part memory of annotated real crops
(:mod:`gaafdex_core.model.part_memory`, ``gaafdex real memory``) and the demo checkpoint
fine-tuned on them through the corrections path (``gaafdex real corrections`` → ``gaafdex
train --corrections``), scored on real images they did not see.

``python benchmarks/real_loop.py [--shared ../shared] [--work DIR] [--mode loso curve ship]
[--arms demo memory fine-tuned …] [--ks 0 5 10 20 all] [--seeds 0 1 2] [--epochs 3]
[--lr 2e-4] [--weight 4] [--exo data/real/exocentric.json] [--synthetic]
[--memory-synthetic 4] [--json OUT]``

- ``loso``: per source, the memory of (and the fine-tune on) the annotations of every other
  source, scored on the source's images (leave one source out), against the demo (every
  memory also holds ``--memory-synthetic`` synthetic crops of each synthetic pair, the
  shipped memory's recipe: ``gaafdex real memory --synthetic 4``; 0: the real crops alone);
- ``ship``: the ship rule's synthetic bounds (docs/real.md) for the demo and the demo
  fine-tuned on every annotation, each with and without the memory of every annotation;
- ``curve``: the correction loop as a lab would run it — a scripted operator corrects K real
  captures (their annotations written as corrected records, as the app's export holds them:
  the tool's crop, the region as the heatmap, the pair's gesture), the memory is built of
  them (and the demo fine-tuned on them), scored on held-out images: a third of each
  source's images per seed, K of the rest corrected, K = 0 the demo itself (and a memory of
  the synthetic crops alone, where there are any). Mean and spread over ``--seeds``.

Each fine-tune starts from the demo, with its own recipe (its ``train_config``), a weak
synthetic set beside the corrections (``--weak-per-pair`` per pair, cluttered real-look with
the scanned YCB drill, seed 0; kept in ``--work``; with ``--exo``, the real exocentric
photos added to its exocentric split, MediaPipe's landmarks beside them), ``--epochs``
epochs, the last epoch kept (no selection on the scored images); ``--synthetic`` also scores
it on the synthetic test split of docs/model_eval.md (the ship rule's bounds). Scores:
contact on the region with the tool's box (the fine map's peak), KLD / SIM / NSS against the
dense GT, the gesture (the real validation's "box" columns,
:func:`gaafdex_core.evaluate_real.evaluate_images`). real_adapt's images only; the reference
captures are not used.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.capture import CameraIntrinsics, RGBDCapture
from gaafdex_core.data.fah import FAHDataset, read_gt
from gaafdex_core.data.real import (
    RealImage,
    labelled_crops,
    leave_one_source_out,
    load_real_annotations,
    real_memory,
)
from gaafdex_core.data.real_exo import load_real_exocentric, write_exocentric
from gaafdex_core.data.synth.dataset import SELECTION_SEED, TEST_SEED, generate_dataset
from gaafdex_core.data.synth.part_crops import SHIPPED_PER_PAIR, synthetic_part_crops
from gaafdex_core.evaluate import evaluate
from gaafdex_core.evaluate_real import evaluate_images, summarise
from gaafdex_core.export import export_labelled
from gaafdex_core.io import read_color, read_json
from gaafdex_core.metrics import score_maps
from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT, load_checkpoint
from gaafdex_core.model.config import TrainConfig
from gaafdex_core.objects import Target
from gaafdex_core.predict import Predictor
from gaafdex_core.train import train

#: what is compared: the demo as shipped, with a part memory of the training images, the
#: demo fine-tuned on their annotations, and that with the memory
ARMS = ("demo", "memory", "fine-tuned", "fine-tuned + memory")
#: the ship rule's synthetic bounds (docs/real.md): the demo's 2.599 + 0.2 and 97.1 % − 5
SHIP_KLD, SHIP_AA = 0.2, 0.05  # over the demo's fine KLD, under its gesture AA
SCAN = str(Path(__file__).with_name("scans") / "ycb_035_power_drill.yaml")
ANNOTATIONS = Path(__file__).parents[1] / "data" / "real" / "annotations.json"


def weak_data(work: Path, per_pair: int) -> Path:
    """The weak synthetic set every fine-tune trains beside the corrections (made once)."""
    out = work / f"weak_{per_pair}"
    if not (out / "Seen").is_dir():
        generate_dataset(out, per_pair=per_pair, seed=0, clutter=(2, 6), look="real",
                         scans=(SCAN,), progress=False)
    return out


def weak_with_exo(weak: Path, photos: Path, shared: Path, work: Path) -> Path:
    """The weak set with the real exocentric photos of ``photos`` in its exocentric split
    (``gaafdex real exo``): a copy of hard links beside it, made once."""
    out = work / "with_real_exo" / weak.name
    if not (out / "Seen").is_dir():
        shutil.copytree(weak, out, copy_function=os.link)
        n, found = write_exocentric(load_real_exocentric(photos, shared), shared, out)
        print(f"{n} real exocentric photos added to the weak set, {found} with a hand",
              flush=True)
    return out


def fine_tune(images: Sequence[RealImage], shared: Path, work: Path, weak: Path, name: str, *,
              epochs: int, lr: float, weight: float) -> Path:
    """The demo fine-tuned on the images' annotations as corrections: its last checkpoint."""
    corrections = work / name / "corrections"
    export_labelled(labelled_crops(images, shared), corrections)
    return fine_tune_export(corrections, work / name / "run", weak, epochs=epochs, lr=lr,
                            weight=weight)


def fine_tune_export(corrections: Path | None, run: Path, weak: Path, *, epochs: int,
                     lr: float, weight: float, seed: int | None = None) -> Path:
    """The demo fine-tuned on an export (all of it: nothing held out) beside the weak set,
    with its own recipe: the last checkpoint of ``run`` (``corrections`` None: on the weak
    set alone, the recipe's own effect)."""
    demo = load_checkpoint(START[0])
    recipe = {k: v for k, v in demo.meta["train_config"].items()
              if k in TrainConfig.__dataclass_fields__}
    recipe.update(data=str(weak), out=str(run), epochs=epochs, lr=lr,
                  corrections=None if corrections is None else str(corrections),
                  correction_weight=weight, holdout_every=0,
                  negatives=None, cache=None, progress=False, device="cpu", bf16=False,
                  val_every=min(10, int(weak.name.rsplit("_", 1)[1])))
    if seed is not None:
        recipe["seed"] = seed
    train(TrainConfig(**recipe), init=str(START[0]))
    return run / read_json(run / "last.json")["last"]


_DEMO: list[Predictor] = []  # one demo predictor for every memory run (its caches kept)
#: the synthetic labelled crops every memory holds beside the real ones (``--memory-synthetic``)
SYNTHETIC: list[Any] = []
#: the checkpoint the fine-tunes start from and the "demo" arm scores (``--init``)
START = [DEMO_CHECKPOINT]


def score(checkpoint: Path | None, images: Sequence[RealImage], shared: Path,
          memory: Sequence[RealImage] = (), *, synthetic_alone: bool = False
          ) -> dict[str, Any]:
    """The box columns of the real validation on ``images``: the demo when ``checkpoint`` is
    None, with a part memory of ``memory``'s annotations (and :data:`SYNTHETIC`) when given,
    or of :data:`SYNTHETIC` alone (``synthetic_alone``)."""
    if checkpoint is None:
        if not _DEMO:
            _DEMO.append(Predictor(START[0], choose_by="task"))
        pred = _DEMO[0]
    else:
        pred = Predictor(checkpoint, choose_by="task")
    pred.part_memory = real_memory(memory, shared, pred.backbone, pred.checkpoint.backbone,
                                   synthetic=SYNTHETIC) if memory or synthetic_alone else None
    rows = evaluate_images(pred, images, shared)
    return {"rows": rows, **summarise(rows)["all"]}


def synthetic(checkpoint: Path | None, work: Path, memory: Sequence[RealImage] = (),
              shared: Path | None = None, *, seed: int = SELECTION_SEED) -> dict[str, float]:
    """Fine KLD and gesture AA on a synthetic split like docs/model_eval.md's (12 per pair,
    protocol crop 224) of ``seed``: the selection split by default (what a rule chooses on),
    :data:`TEST_SEED` for the headline report; with ``memory``, the maps as
    prediction would show them with the tool named: the part memory's of those images'
    annotations where it holds the test image's tool and task, else the heads'."""
    test = work / f"test_{seed}"
    if not (test / "Seen").is_dir():
        generate_dataset(test, per_pair=12, seed=seed, splits=("test",), progress=False)
    r = evaluate(test, checkpoint or START[0], latency_runs=1)
    out = {"KLD": r["fine"]["KLD"], "AA": r["gesture_accuracy"]["aa"]}
    if memory:
        assert shared is not None
        pred = Predictor(checkpoint or START[0])
        pred.part_memory = real_memory(memory, shared, pred.backbone,
                                       pred.checkpoint.backbone, synthetic=SYNTHETIC)
        maps, gts, held = [], [], 0
        for im in FAHDataset.load(test, need_train=False).test:
            rgb = read_color(im.path)
            h, w = rgb.shape[:2]
            cap = RGBDCapture(rgb, np.full((h, w), np.nan, np.float32),
                              CameraIntrinsics(w, h, float(w), float(w), w / 2, h / 2))
            heat = pred.memory_map(cap, Target(), im.tool, im.task)
            held += heat is not None
            maps.append(pred.maps(cap.color, im.task)["fine"] if heat is None else heat)
            gts.append(read_gt(im))
        out["KLD"] = score_maps(maps, gts, protocol="crop", crop_size=pred.image_size)["KLD"]
        out["memory_images"] = held
    return out


def stratified_split(images: Sequence[RealImage], seed: int) -> tuple[list[RealImage],
                                                                      list[RealImage]]:
    """(pool, held out): a third of each source's images held out, chosen by ``seed``; the
    pool shuffled by the same seed (its first K are the K corrected)."""
    rng = np.random.default_rng(seed)
    pool, held = [], []
    for source in sorted({im.source for im in images}):
        mine = [im for im in images if im.source == source]
        order = rng.permutation(len(mine))
        n_held = max(1, round(len(mine) / 3))
        held += [mine[i] for i in order[:n_held]]
        pool += [mine[i] for i in order[n_held:]]
    return [pool[i] for i in rng.permutation(len(pool))], held


def run_loso(images: list[RealImage], shared: Path, work: Path, weak: Path,
             args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {arm: [] for arm in ARMS}
    for source, (train_images, held) in leave_one_source_out(images).items():
        out["demo"] += score(None, held, shared)["rows"]
        out["memory"] += score(None, held, shared, memory=train_images)["rows"]
        if "fine-tuned" in args.arms:
            ck = fine_tune(train_images, shared, work, weak, f"loso_{source}",
                           epochs=args.epochs, lr=args.lr, weight=args.weight)
            out["fine-tuned"] += score(ck, held, shared)["rows"]
            out["fine-tuned + memory"] += score(ck, held, shared, memory=train_images)["rows"]
        print(f"held out {source}: done", flush=True)
    return out


def run_curve(images: list[RealImage], shared: Path, work: Path, weak: Path,
              args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for seed in args.seeds:
        pool, held = stratified_split(images, seed)
        for k in args.ks:
            n = len(pool) if k == "all" else int(k)
            arms: dict[str, Any] = {"memory": score(None, held, shared, memory=pool[:n])}
            if n == 0 and SYNTHETIC:  # before any correction, the synthetic crops alone
                arms["memory of the synthetic crops alone"] = score(None, held, shared,
                                                                    synthetic_alone=True)
            if "fine-tuned" in args.arms:
                ck = None if n == 0 else fine_tune(pool[:n], shared, work, weak,
                                                   f"curve_s{seed}_k{n}", epochs=args.epochs,
                                                   lr=args.lr, weight=args.weight)
                arms["fine-tuned"] = score(ck, held, shared)
                arms["synthetic"] = synthetic(ck, work) if args.synthetic else None
            for arm, s in arms.items():
                if arm == "synthetic":
                    continue
                out.setdefault(arm, {}).setdefault(str(k), []).append(
                    {"seed": seed, "K": n, "held": len(held), "cases": s["cases"],
                     "box_hit": s["box_hit"], "KLD": s["KLD"], "gesture_ok": s["gesture_ok"],
                     "synthetic": arms.get("synthetic") if arm == "fine-tuned" else None})
                print(f"seed {seed} K={n} {arm}: contact on region {100 * s['box_hit']:.0f} % "
                      f"of {s['cases']}, KLD {s['KLD']:.3f}, gesture "
                      f"{100 * s['gesture_ok']:.0f} %", flush=True)
    return out


def run_ship(images: list[RealImage], shared: Path, work: Path, weak: Path,
             args: argparse.Namespace) -> dict[str, Any]:
    """The ship rule's synthetic bounds for each candidate (docs/real.md): the demo and the
    demo fine-tuned on every annotation, each with and without the memory of every one."""
    out: dict[str, Any] = {"demo": synthetic(None, work),
                           "memory": synthetic(None, work, images, shared)}
    if "fine-tuned" in args.arms:
        ck = fine_tune(images, shared, work, weak, f"ship_w{args.weight:g}", epochs=args.epochs,
                       lr=args.lr, weight=args.weight)
        out["fine-tuned"] = dict(synthetic(ck, work), checkpoint=str(ck))
        out["fine-tuned + memory"] = synthetic(ck, work, images, shared)
    demo = out["demo"]
    for arm, m in out.items():
        ok = m["KLD"] <= demo["KLD"] + SHIP_KLD and m["AA"] >= demo["AA"] - SHIP_AA
        print(f"selection split (seed {SELECTION_SEED}), {arm}: fine KLD {m['KLD']:.3f}, "
              f"gesture AA {100 * m['AA']:.1f} % — {'within' if ok else 'OUTSIDE'} the ship "
              "rule's bounds", flush=True)
    if "fine-tuned" in out:  # reported on the headline test split, never chosen on it
        out["fine-tuned"]["test"] = synthetic(Path(out["fine-tuned"]["checkpoint"]), work,
                                              seed=TEST_SEED)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", default=os.environ.get("GAAFDEX_SHARED", "../shared"))
    ap.add_argument("--work", help="keep the weak set and the runs here (default: a temporary "
                    "folder)")
    ap.add_argument("--mode", nargs="+", default=["loso", "curve"],
                    choices=["loso", "curve", "ship"])
    ap.add_argument("--ks", nargs="+", default=["0", "5", "10", "20", "all"])
    ap.add_argument("--arms", nargs="+", default=list(ARMS), choices=ARMS,
                    help="loso: what to compare (memory runs are cheap, fine-tunes minutes)")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--lr", type=float, default=2e-4)
    ap.add_argument("--weight", type=float, default=4.0, help="the corrections' loss weight")
    ap.add_argument("--weak-per-pair", type=int, default=8)
    ap.add_argument("--init", metavar="CKPT", help="the checkpoint the fine-tunes start from "
                    "and the demo arm is (default: the shipped demo, which was fine-tuned on "
                    "every real source: for leave one source out give one that saw none)")
    ap.add_argument("--exo", metavar="PHOTOS", help="every fine-tune's weak set also holds "
                    "these real exocentric photos (data/real/exocentric.json)")
    ap.add_argument("--synthetic", action="store_true",
                    help="curve: also score each run on the synthetic test split")
    ap.add_argument("--memory-synthetic", type=int, default=SHIPPED_PER_PAIR, metavar="S",
                    help="synthetic crops of each synthetic pair in every memory (0: none)")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args()
    shared = Path(args.shared)
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="gaafdex_real_loop_"))
    if args.init:
        START[0] = Path(args.init)
    images = load_real_annotations(ANNOTATIONS, shared)
    t0 = time.perf_counter()
    if args.memory_synthetic:
        SYNTHETIC[:] = synthetic_part_crops(args.memory_synthetic, scans=(SCAN,))
    weak = weak_data(work, args.weak_per_pair)
    if args.exo:
        weak = weak_with_exo(weak, Path(args.exo), shared, work)
    result: dict[str, Any] = {"epochs": args.epochs, "lr": args.lr, "weight": args.weight}
    if "loso" in args.mode:
        r = run_loso(images, shared, work, weak, args)
        result["loso"] = r
        arms = [a for a in ARMS if r[a]]
        print("\n| held out | cases | " + " | ".join(
            f"{a}: contact on region (box) / KLD / gesture" for a in arms) + " |")
        print("| --- " * (2 + len(arms)) + "|")
        for source in [*sorted({row["source"] for row in r["demo"]}), "all"]:
            cells = []
            for a in arms:
                m = summarise([x for x in r[a] if source in ("all", x["source"])])["all"]
                cells.append(f"{100 * m['box_hit']:.0f} % / {m['KLD']:.3f} / "
                             f"{100 * m['gesture_ok']:.0f} %")
            n = sum(1 for x in r["demo"] if source in ("all", x["source"]))
            print(f"| {source} | {n} | " + " | ".join(cells) + " |")
    if "curve" in args.mode:
        r = run_curve(images, shared, work, weak, args)
        result["curve"] = r
        print("\n| arm | K corrected captures | held-out cases | contact on region (box), "
              "mean ± sd | KLD | gesture |")
        print("| --- " * 6 + "|")
        for arm, curve in r.items():
            for k, runs in curve.items():
                hits = [x["box_hit"] for x in runs]
                print(f"| {arm} | {k} ({', '.join(str(x['K']) for x in runs)}) | "
                      f"{', '.join(str(x['cases']) for x in runs)} | "
                      f"{100 * np.mean(hits):.0f} ± {100 * np.std(hits):.0f} % | "
                      f"{np.mean([x['KLD'] for x in runs]):.3f} | "
                      f"{100 * np.mean([x['gesture_ok'] for x in runs]):.0f} % |")
    if "ship" in args.mode:
        result["ship"] = run_ship(images, shared, work, weak, args)
    print(f"\n{(time.perf_counter() - t0) / 60:.1f} min; work folder {work}")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1, default=str) + "\n")


if __name__ == "__main__":
    main()
