"""Benchmark: choosing the named tool's object — the tool classifier
(:mod:`gaafdex_core.model.tool_id`) against the rule before it (the heads' task score on each
crop) and against class means of the same features.

``python benchmarks/tool_id.py [--shared ../shared] [--fit-repeats 6] [--test-repeats 2]
[--negatives 300] [--without SOURCE …] [--context box|crop] [--token-budget N]
[--token-clusters K] [--fresh IMAGE_ID …]
[--write checkpoints/demo/gaafdex_demo.tools.json]``

Exemplar crops: synthetic cluttered scenes of every task–tool pair (``--fit-repeats`` each,
seed 6161, with the scanned YCB drill), the tool's candidate labelled with its tool;
synthetic non-tool candidates (``negative_crops``, seed 6262) as ``none``; the real
annotated tools of ``data/real/annotations.json`` and the images' other objects (``none``).

Measured, each case with the tool named (``--tool``) and with only the task:
- **real, leave one source out**: class means fitted on the synthetic crops and the real
  crops of every other source, scored on the held-out source's images (every annotated
  object a candidate; an image's several instances of the tool are one case per task);
- **synthetic**: fresh scenes (seed 6363, ``--test-repeats`` each), the candidates of
  ``gaafdex objects``, the right one holding most of the GT heat.

Also, with no tool named, the gesture: the heads' likeliest (the paper's) against the one
FAH pairs with the task and the classifier's likeliest tool of the task
(``--gesture-from tool``, :meth:`~gaafdex_core.model.tool_id.ToolClassifier.task_gesture`),
on every real annotated object × task (its box; the classifier leave one source out) and
on the synthetic test scenes' tools (``--checkpoint``: whose heads).

Rules: ``task score`` (before: the heads' task score), ``P(tool)`` (the classifier alone,
``--choose-by tool-alone``), ``P(tool) × task score`` (the default), ``class means × task
score`` (nearest class means instead of the classifier), and four measured and not adopted
(docs/real.md): ``token kNN`` (:func:`token_scores`: the named tool's exemplar tokens
against the non-tools', of the synthetic and real crops, or of the real crops alone), alone
and × P(tool). The crops are seen in the
``--context`` (default ``box``: outside the candidate's box filled; ``crop``: as the heads
see them). With ``--write`` the classifier fitted on all the exemplars
(synthetic and every real source) is written where the Predictor finds it
(``<stem>.tools.json``).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from crops import scenes  # benchmarks/crops.py: synthetic scenes with their tool

from gaafdex_core.data.real import load_real_annotations
from gaafdex_core.data.synth.negatives import negative_crops
from gaafdex_core.evaluate_real import image_capture
from gaafdex_core.model.part_memory import crop_tokens
from gaafdex_core.model.tool_id import CONTEXTS, FILL_RGB, NONE, fit_classifier
from gaafdex_core.objects import Target
from gaafdex_core.predict import Predictor
from gaafdex_core.taxonomy import gesture_for

SCAN = str(Path(__file__).with_name("scans") / "ycb_035_power_drill.yaml")
ANNOTATIONS = Path(__file__).parents[1] / "data" / "real" / "annotations.json"


#: token kNN: a candidate's score is the mean of the best quarter of its tokens' margins,
#: the mean of each token's TOP_K best cosines to the named tool's exemplar tokens minus the
#: same to the non-tools' (block-9 keys, as the part memory's, of the tokens inside the box)
TOKEN_TOP_K, TOKEN_SHARE, TOKEN_TEMPERATURE = 3, 0.25, 20.0


def box_tokens(pred: Predictor, images: list[np.ndarray]) -> list[np.ndarray]:
    """Each image's block-9 keys (:func:`crop_tokens`, float16) of the tokens whose patch is
    mostly not the box context's fill (all of a crop without it)."""
    tok = crop_tokens(pred.backbone, images)
    g, p = tok.shape[1], pred.backbone.patch_size
    out = []
    for im, t in zip(images, tok, strict=True):
        x = cv2.resize(im, (g * p, g * p), interpolation=cv2.INTER_AREA).astype(int)
        shown = (np.abs(x - np.array(FILL_RGB)).sum(-1) > 3).reshape(g, p, g, p).mean((1, 3))
        out.append(t[shown >= 0.5].astype(np.float16))
    return out


def centroids(x: torch.Tensor, k: int, iterations: int = 10) -> torch.Tensor:
    """``k`` unit centroids of unit vectors ``x`` (spherical k-means from a fixed random
    start; a cluster left empty keeps its centre)."""
    g = torch.Generator().manual_seed(0)
    c = x[torch.randperm(len(x), generator=g)[:k]].clone()
    for _ in range(iterations):
        nearest = torch.cat([(x[i:i + 8192] @ c.T).argmax(1) for i in range(0, len(x), 8192)])
        sums = torch.zeros_like(c).index_add_(0, nearest, x)
        kept = torch.bincount(nearest, minlength=k) > 0
        c[kept] = torch.nn.functional.normalize(sums[kept], dim=1)
    return c


def token_banks(rows: list[tuple[str, np.ndarray]], budget: int = 0, clusters: int = 0
                ) -> dict[str, torch.Tensor]:
    """Per label, every exemplar's tokens stacked (``budget`` > 0: at most that many of each
    exemplar's, a fixed random subset; ``clusters`` > 0: at most that many centroids of a
    label's tokens — what a shipped bank could hold)."""
    rng = np.random.default_rng(0)
    by: dict[str, list[np.ndarray]] = {}
    for label, tok in rows:
        if budget and len(tok) > budget:
            tok = tok[np.sort(rng.choice(len(tok), budget, replace=False))]
        by.setdefault(label, []).append(tok)
    out = {k: torch.from_numpy(np.concatenate(v).astype(np.float32)) for k, v in by.items()}
    return {k: centroids(v, clusters) if clusters and len(v) > clusters else v
            for k, v in out.items()}


def token_scores(tokens: list[np.ndarray], tool: str, banks: dict[str, torch.Tensor]
                 ) -> np.ndarray:
    """Per candidate, the token kNN score for ``tool`` (:data:`TOKEN_TOP_K`)."""
    def near(x: torch.Tensor, bank: torch.Tensor | None) -> torch.Tensor:
        if bank is None or not len(bank):
            return torch.full((len(x),), -1.0)
        return (x @ bank.T).topk(min(TOKEN_TOP_K, len(bank)), dim=1).values.mean(1)
    out = []
    for t in tokens:
        if not len(t):
            out.append(-9.0)
            continue
        x = torch.from_numpy(t.astype(np.float32))
        d = (near(x, banks.get(tool)) - near(x, banks.get(NONE))).sort().values
        out.append(float(d[-max(1, int(len(d) * TOKEN_SHARE)):].mean()))
    return np.array(out)


def synthetic_scenes(pred: Predictor, repeats: int, seed: int, context: str) -> list[dict]:
    """Each scene: its task, tool, candidates' embeddings and task scores, the right index
    (as a set: a real image's every instance of the tool is right)."""
    out = []
    for sc in scenes(repeats, seed, clutter=(2, 6), look="real", scans=(SCAN,)):
        if sc.best is None:
            continue
        images = pred.tool_images(sc.capture, sc.targets, context)
        maps = pred.target_maps(sc.capture, sc.task, sc.targets)
        out.append({"task": sc.task, "tool": sc.tool, "emb": pred.embeddings(images),
                    "tok": box_tokens(pred, images),
                    "task_score": np.array([float(m["task_score"]) for m in maps]),
                    "right": {sc.best},
                    "heads_gesture": int(np.argmax(maps[sc.best]["gesture_scores"]))})
    return out


def real_cases(pred: Predictor, shared: Path, context: str, without: tuple[str, ...] = ()
               ) -> tuple[list[dict], list[tuple], list[dict]]:
    """The real cases (as :func:`synthetic_scenes`' rows, with the source), the real
    exemplars (embedding, label, source) and the gesture cases (every annotated object ×
    task: its embedding, the heads' gesture on its box), the sources ``without`` left out."""
    cases, exemplars, gestures = [], [], []
    for im in load_real_annotations(ANNOTATIONS, shared):
        if im.source in without:
            continue
        cap = image_capture(im, shared)
        boxes = [o.box for o in im.objects] + [b for _, b in im.others]
        targets = [Target.from_box(list(b), cap) for b in boxes]
        images = pred.tool_images(cap, targets, context)
        emb, tok = pred.embeddings(images), box_tokens(pred, images)
        labels = [o.tool for o in im.objects] + [NONE] * len(im.others)
        exemplars += [(e, lab, im.source, t) for e, lab, t in zip(emb, labels, tok, strict=True)]
        task_maps: dict[str, list] = {}  # every candidate's, once per task
        asked = set()  # an image's several instances of a tool are one question per task
        for k, obj in enumerate(im.objects):
            for task in obj.regions:
                if task not in task_maps:
                    task_maps[task] = pred.target_maps(cap, task, targets)
                gestures.append({"task": task, "tool": obj.tool, "emb": emb[k],
                                 "source": im.source, "heads_gesture": int(np.argmax(
                                     task_maps[task][k]["gesture_scores"]))})
                if (obj.tool, task) in asked:
                    continue
                asked.add((obj.tool, task))
                maps = task_maps[task]
                same = {j for j, o in enumerate(im.objects) if o.tool == obj.tool}
                cases.append({"task": task, "tool": obj.tool, "emb": emb, "right": same,
                              "tok": tok,
                              "task_score": np.array([float(m["task_score"]) for m in maps]),
                              "source": im.source, "image": im.id})
    return cases, exemplars, gestures


def class_means(embeddings: np.ndarray, labels: list[str]) -> tuple[list[str], np.ndarray]:
    """The classes and their normalised mean embeddings (the simpler classifier)."""
    classes = sorted(set(labels))
    lab = np.array(labels)
    means = np.stack([embeddings[lab == c].mean(axis=0) for c in classes])
    return classes, means / np.linalg.norm(means, axis=1, keepdims=True)


def choices(rows: list[dict], model) -> dict[str, list[bool]]:
    """Per rule, whether each row's right candidate (any instance of the named tool) is
    chosen."""
    classifier, (classes, means), banks, real_banks = model
    out: dict[str, list[bool]] = {"task score (before)": [], "P(tool)": [],
                                  "P(tool) × task score": [], "class means × task score": [],
                                  "token kNN": [], "token kNN (real exemplars)": [],
                                  "P(tool) × token kNN": [],
                                  "P(tool) × token kNN (real exemplars)": []}
    for r in rows:
        ts, right = r["task_score"], r["right"]
        p = classifier.tool_scores(r["emb"], r["tool"])
        z = 20.0 * r["emb"] @ means.T
        q = np.exp(z - z.max(axis=1, keepdims=True))
        q = (q / q.sum(axis=1, keepdims=True))[:, classes.index(r["tool"])] \
            if r["tool"] in classes else np.zeros(len(ts))
        out["task score (before)"].append(int(np.argmax(ts)) in right)
        out["P(tool)"].append(int(np.argmax(p)) in right)
        out["P(tool) × task score"].append(int(np.argmax(p * ts)) in right)
        out["class means × task score"].append(int(np.argmax(q * ts)) in right)
        for name, b in (("token kNN", banks), ("token kNN (real exemplars)", real_banks)):
            if not b:  # no exemplar tokens (fitted on synthetic crops alone): no choice
                continue
            k = token_scores(r["tok"], r["tool"], b)
            soft = np.exp(TOKEN_TEMPERATURE * (k - k.max()))
            out[name].append(int(np.argmax(k)) in right)
            out[f"P(tool) × {name}"].append(int(np.argmax(p * soft)) in right)
    return out


def table(title: str, groups: dict[str, list[dict]], protos_of) -> None:
    print(f"\n{title}\n")
    print("| held out | cases (multi-object) | task score (before) | P(tool) | "
          "P(tool) × task score | class means × task score | token kNN | token kNN (real "
          "exemplars) | P(tool) × token kNN | P(tool) × token kNN (real exemplars) |")
    print("| --- " * 10 + "|")
    total: dict[str, list[bool]] = {}
    for name, rows in groups.items():
        multi = [r for r in rows if len(r["emb"]) > 1]
        if not multi:
            continue
        got = choices(multi, protos_of(name))
        for k, v in got.items():
            total.setdefault(k, []).extend(v)
        print(f"| {name} | {len(rows)} ({len(multi)}) | "
              + " | ".join(f"{np.mean(v):.0%}" if v else "–" for v in got.values()) + " |")
    n = len(next(iter(total.values()))) if total else 0
    print(f"| all | ({n}) | " + " | ".join(f"{np.mean(v):.0%}" if v else "–"
                                          for v in total.values()) + " |")


def exemplar_sets(pred: Predictor, shared: Path, fit_repeats: int, test_repeats: int,
                  negatives: int, context: str, without: tuple[str, ...] = ()) -> dict:
    """The synthetic exemplars (embedding, label), the synthetic test scenes, the real cases
    and the real exemplars, their crops seen in ``context`` (the negatives are crops)."""
    fit_scenes = synthetic_scenes(pred, fit_repeats, 6161, context)
    syn = [(r["emb"][next(iter(r["right"]))], r["tool"], r["tok"][next(iter(r["right"]))])
           for r in fit_scenes]
    negs = []
    for crop, _ in negative_crops(6262):
        negs.append(crop)
        if len(negs) == negatives:
            break
    syn += [(e, NONE, t) for e, t in zip(pred.embeddings(negs), box_tokens(pred, negs),
                                         strict=True)]
    real, exemplars, gestures = real_cases(pred, shared, context, without)
    return {"syn": syn, "test": synthetic_scenes(pred, test_repeats, 6363, context), "real": real,
            "exemplars": exemplars, "negatives": len(negs), "gestures": gestures}


def gesture_outcomes(rows: list[dict], classifier_of) -> list[tuple[bool, bool]]:
    """Per gesture case (a real object × task, a synthetic scene's tool: its task, tool,
    embedding, the heads' gesture), whether the gesture is the pair's: the heads' likeliest,
    and the one of the classifier's likeliest tool of the task (``--gesture-from tool``;
    ``classifier_of(row)``: the classifier that scores the row)."""
    out = []
    for r in rows:
        want = gesture_for(r["task"], r["tool"])
        ours = classifier_of(r).task_gesture(r["emb"], r["task"])
        out.append((r["heads_gesture"] == want, ours is not None and ours[0] == want))
    return out


def gesture_table(title: str, groups: dict[str, list[tuple[bool, bool]]]) -> None:
    print(f"\n{title}\n\n| held out | cases | the heads' gesture (the paper's) | the "
          "classifier's likeliest tool of the task (ours) |\n| --- | --- | --- | --- |")
    for name, got in groups.items():
        heads, ours = np.mean(got, axis=0)
        print(f"| {name} | {len(got)} | {heads:.0%} | {ours:.0%} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", default=os.environ.get("GAAFDEX_SHARED", "../shared"))
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--fit-repeats", type=int, default=6)
    ap.add_argument("--test-repeats", type=int, default=2)
    ap.add_argument("--negatives", type=int, default=300)
    ap.add_argument("--write", metavar="FILE.tools.json")
    ap.add_argument("--context", default=CONTEXTS[0], choices=CONTEXTS,
                    help="what a crop shows around the candidate (box: outside it filled)")
    ap.add_argument("--token-budget", type=int, default=0, metavar="N",
                    help="token kNN: at most N tokens of each exemplar crop (0: all)")
    ap.add_argument("--token-clusters", type=int, default=0, metavar="K",
                    help="token kNN: each label's tokens as at most K centroids (0: all)")
    ap.add_argument("--fresh", nargs="+", default=[], metavar="IMAGE_ID",
                    help="also a table of these images' questions alone (a rule's fresh test)")
    ap.add_argument("--without", nargs="+", default=[], metavar="SOURCE",
                    help="leave these real sources out entirely (exemplars and cases)")
    args = ap.parse_args()
    shared = Path(args.shared)
    pred = Predictor(args.checkpoint)
    t0 = time.perf_counter()
    data = exemplar_sets(pred, shared, args.fit_repeats, args.test_repeats, args.negatives,
                         args.context, tuple(args.without))
    syn, real, exemplars = data["syn"], data["real"], data["exemplars"]
    print(f"exemplars: {len(syn)} synthetic ({data['negatives']} none), {len(exemplars)} "
          f"real; {time.perf_counter() - t0:.0f} s")

    fits: dict[tuple[str | None, bool], Any] = {}  # each fit once (the tables share them)

    def fit(held_out: str | None, real_too: bool = True):
        if (held_out, real_too) in fits:
            return fits[held_out, real_too]
        real_rows = [(e, lab, t) for e, lab, s, t in exemplars if real_too and s != held_out]
        rows = syn + real_rows
        emb, labels = np.stack([e for e, _, _ in rows]), [lab for _, lab, _ in rows]
        used = ["synthetic", *sorted({s for _, _, s, _ in exemplars
                                      if real_too and s != held_out})]
        fits[held_out, real_too] = (fit_classifier(emb, labels, backbone=pred.backbone_id,
                                                   sources=used, context=args.context),
                                    class_means(emb, labels),
                                    token_banks([(lab, t) for _, lab, t in rows],
                                                args.token_budget, args.token_clusters),
                                    token_banks([(lab, t) for _, lab, t in real_rows],
                                                args.token_budget, args.token_clusters))
        return fits[held_out, real_too]

    by_source: dict[str, list[dict]] = {}
    for r in real:
        by_source.setdefault(r["source"], []).append(r)
    table("real, leave one source out (fitted on synthetic + the other sources)",
          by_source, fit)
    if args.fresh:
        fresh = {s: [r for r in rows if r["image"] in args.fresh] for s, rows in by_source.items()}
        table(f"real, the fresh images' questions ({', '.join(args.fresh)}), leave one source "
              "out", {s: rows for s, rows in fresh.items() if rows}, fit)
    synthetic_only = fit(None, real_too=False)
    table("real, fitted on synthetic crops alone", by_source, lambda _: synthetic_only)
    everything = fit(None)
    table("synthetic scenes (seed 6363), fitted on synthetic + every real source",
          {"synthetic": data["test"]}, lambda _: everything)
    loso = {src: fit(src)[0] for src in {g["source"] for g in data["gestures"]}}
    got = gesture_outcomes(data["gestures"], lambda r: loso[r["source"]])
    by: dict[str, list[tuple[bool, bool]]] = {}
    for g, o in zip(data["gestures"], got, strict=True):
        by.setdefault(g["source"], []).append(o)
    gesture_table("gestures with no tool named, real, leave one source out (every annotated "
                  "object × task, on its box)", {**dict(sorted(by.items())), "all": got})
    syn_gestures = [dict(r, emb=r["emb"][next(iter(r["right"]))]) for r in data["test"]]
    gesture_table("gestures with no tool named, synthetic scenes (seed 6363, the tool's "
                  "candidate), fitted on synthetic + every real source",
                  {"synthetic": gesture_outcomes(syn_gestures, lambda _: everything[0])})
    if args.write:
        everything[0].save(args.write)
        print(f"wrote {args.write}: {len(everything[0].classes)} classes, "
              f"{sum(everything[0].counts)} crops")


if __name__ == "__main__":
    main()
