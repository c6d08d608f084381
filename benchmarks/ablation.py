"""Benchmark: the paper's ablations and hyper-parameter study, reproduced on synthetic data.

``python benchmarks/ablation.py [--per-pair 8] [--epochs 5] [--seeds 0 1] [--headline]
[--figure docs/ablation.png]`` trains GAAF-Dex at the defaults (TrainConfig: the paper's
recipe, LOCATE's optimiser, MLP, image pipeline and k-means, L_cos on the keys less their
bias) on a reduced synthetic benchmark and changes one thing per run: L_cos on the frozen
keys with their bias (the paper's letter, where L_cos is zero by construction), w/o PartSelect
(the plain CAM prototype) in either space, w/o the concentration loss (λc = 0), L_cos in the
projected space (ours), one plain SGD group, our MLP, squashed images, the concentration loss
averaged over the classes, k-means++ with 20 iterations, AdamW, all of our departures at once
(``OUR_RECIPE`` but the image size); "w/o the fine branch" is the coarse map of the full run
(LOCATE-style). The headline runs (``HEADLINE``) are trained once per ``--seeds`` seed (the
training seed; the data stay seed 0) and reported as the mean with each seed's value, so the
noise level is in the table; the rest use the first seed. Then the study of the fine ROI
radius r, FuncExtract's τ and PartSelect's K, around the full run.
Each run is scored on the dataset's own test split by the published protocol (both maps at
the crop size): KLD/SIM/NSS and gesture AA. A run whose ``best`` checkpoint is already in
``--work`` with the same settings is not trained again.

Reduced, and stated: images at 256 → random 224 crops (not 512 → 448), ``--per-pair``
images per task–tool pair and split, ``--epochs`` epochs; r is given in pixels at
448 and scaled to the reduced input. One shared feature cache, so the backbone runs once.
Prints the tables (Markdown) and writes the figure (r, τ, K against KLD/SIM/NSS and AA).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import tempfile
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from gaafdex_core.data.synth.dataset import generate_dataset
from gaafdex_core.evaluate import evaluate
from gaafdex_core.model.config import OUR_RECIPE, TrainConfig
from gaafdex_core.train import train

R_AT_448 = (15.0, 30.0, 60.0, 120.0)
TAUS = (0.7, 0.9, 0.99)
KS = (2, 3, 5)


FULL, PROJECTED = "full (the defaults)", "L_cos in the projected space (ours)"
FROZEN = "L_cos on the frozen keys, bias included (the paper's letter: it cannot act)"
FROZEN_CAM = "w/o PartSelect, on the frozen keys"
NO_PARTSELECT, NO_CONCENTRATION = "w/o PartSelect (CAM prototype)", "w/o concentration loss"
PLAIN_SGD = "one plain SGD group, no schedule (`--optimizer sgd`)"
OUR_MLP = "our MLP (`--mlp ours`)"
SQUASH = "images squashed to a square (`--resize-aspect squash`, ours before)"
MEAN_CONCENTRATION = "concentration loss averaged over the classes (LOCATE's code: λc / 6)"
KMEANS_OURS = "k-means++, at most 20 iterations (ours before)"
ADAMW = "AdamW, lr 5e-4, weight decay 1e-4 (ours)"
HEADLINE = (FULL, FROZEN, NO_PARTSELECT, FROZEN_CAM, NO_CONCENTRATION, PROJECTED, PLAIN_SGD,
            OUR_MLP, SQUASH, MEAN_CONCENTRATION, KMEANS_OURS)


def runs(scale: float) -> dict[str, dict[str, Any]]:
    """Each run's changes to the defaults (r scaled from 448 to the input)."""
    ours = {k: v for k, v in OUR_RECIPE.items() if k not in ("image_size", "resize")}  # r: at 224
    adamw = {k: OUR_RECIPE[k] for k in ("optimizer", "lr", "weight_decay")}
    out: dict[str, dict[str, Any]] = {
        FULL: {},
        FROZEN: {"proto_space": "frozen"},
        NO_PARTSELECT: {"part_select": "cam"},
        FROZEN_CAM: {"proto_space": "frozen", "part_select": "cam"},
        NO_CONCENTRATION: {"lam": 0.0},
        PROJECTED: {"proto_space": "projected"},
        PLAIN_SGD: {"optimizer": "sgd"},
        OUR_MLP: {"mlp": "ours"},
        SQUASH: {"resize_aspect": "squash"},
        MEAN_CONCENTRATION: {"lam": 0.07 / 6},
        KMEANS_OURS: {"kmeans_init": "k-means++", "kmeans_iters": 20},
        ADAMW: adamw,
        "ours (every departure)": ours,
    }
    for r in R_AT_448:
        if r != 60.0:
            out[f"r = {r:g} px"] = {"roi_radius_px": r * scale}
    for tau in TAUS:
        if tau != 0.9:
            out[f"τ = {tau:g}"] = {"tau": tau}
    for k in KS:
        if k != 3:
            out[f"K = {k}"] = {"kmeans_k": k}
    return out


def run_folder(runs_root: Path, cfg: TrainConfig) -> Path:
    """A run's folder, named by its settings (so a row that repeats another's is not trained
    twice, and a renamed row keeps its run)."""
    settings = {k: v for k, v in asdict(cfg).items() if k != "out"}
    digest = hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]
    return runs_root / f"{digest}_seed{cfg.seed}"


def run_all(work: Path, *, per_pair: int, epochs: int, image_size: int, resize: int,
            seeds: tuple[int, ...] = (0,), only: list[str] | None = None,
            headline_only: bool = False) -> dict[str, Any]:
    """Generate the data once, train and evaluate every run (a headline run once per seed);
    returns the results by run name, each with its per-seed values under ``seeds``."""
    data = work / "data"
    if not (data / "synth.json").exists():
        generate_dataset(data, per_pair=per_pair, seed=0, progress=False)
    scale = image_size / 448
    results: dict[str, Any] = {}
    for name, change in runs(scale).items():
        if (only and not any(o in name for o in only)) or (headline_only
                                                              and name not in HEADLINE):
            continue
        per_seed = {}
        for seed in seeds if name in HEADLINE else seeds[:1]:
            t0 = time.perf_counter()
            settings = {"image_size": image_size, "resize": resize, "epochs": epochs,
                        "val_every": max(2, min(10, per_pair // 2)),
                        "roi_radius_px": 60.0 * scale, "bf16": False, "progress": False,
                        "seed": seed, **change}
            cfg = TrainConfig(data=str(data), out="", cache=str(work / "cache"), **settings)
            folder = run_folder(work / "runs", cfg)
            cfg = replace(cfg, out=str(folder))
            done = folder / "best.json"
            if not (done.exists() and json.loads(done.read_text()).get("train_config")
                    == asdict(cfg) and len(list(folder.glob("epoch_*.json"))) == epochs):
                train(cfg)
            r = evaluate(data, folder / "best", latency_runs=1)
            per_seed[seed] = {"fine": r["fine"], "coarse": r["coarse_only_baseline"],
                              "prior": r["centred_prior_baseline"],
                              "gesture_aa": r["gesture_accuracy"]["aa"],
                              "seconds": time.perf_counter() - t0}
            print(f"{name}, seed {seed}: fine KLD {r['fine']['KLD']:.3f}, AA "
                  f"{100 * r['gesture_accuracy']['aa']:.1f} % "
                  f"({per_seed[seed]['seconds']:.0f} s)", flush=True)
        results[name] = {"change": change, "seeds": per_seed, **mean_over_seeds(per_seed)}
    return results


def mean_over_seeds(per_seed: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """The seeds' mean of each map metric (fine, coarse, prior) and of the gesture AA."""
    runs_ = list(per_seed.values())
    out: dict[str, Any] = {key: {m: sum(r[key][m] for r in runs_) / len(runs_)
                                 for m in ("KLD", "SIM", "NSS")}
                           for key in ("fine", "coarse", "prior")}
    out["gesture_aa"] = sum(r["gesture_aa"] for r in runs_) / len(runs_)
    return out


def tables(results: dict[str, Any]) -> str:
    """The ablation table and the r / τ / K study, as Markdown: a run of several seeds shows
    the mean, then each seed's KLD and AA."""
    def row(name: str, r: dict[str, Any], key: str = "fine", aa: bool = True) -> str:
        m = r[key]
        cells = [f"{m['KLD']:.3f}", f"{m['SIM']:.3f}", f"{m['NSS']:.3f}",
                 f"{100 * r['gesture_aa']:.1f}" if aa else "—"]
        seeds = r.get("seeds", {})
        if len(seeds) > 1:
            cells[0] += " (" + " / ".join(f"{s[key]['KLD']:.3f}" for s in seeds.values()) + ")"
            if aa:
                cells[3] += " (" + " / ".join(f"{100 * s['gesture_aa']:.1f}"
                                              for s in seeds.values()) + ")"
        return f"| {name} | " + " | ".join(cells) + " |"

    head = ["| run | KLD ↓ | SIM ↑ | NSS ↑ | gesture AA % |", "| --- | --- | --- | --- | --- |"]
    lines = ["Ablations (fine map unless said; several seeds: mean (each seed)):", "", *head]
    for name, r in results.items():
        if name.startswith(("r =", "τ =", "K =")):
            continue
        lines.append(row(name, r))
        if name == FULL:
            lines.append(row("w/o the fine branch (its coarse map)", r, "coarse"))
            lines.append(row("centred Gaussian prior", r, "prior", aa=False))
    lines += ["", "Hyper-parameters, around the full run (r = 60 px at 448, τ = 0.9, K = 3; "
              "first seed):", "", *head]
    if FULL in results:
        base = results[FULL]["seeds"]
        lines.append(row(f"{FULL} (base)", next(iter(base.values()))))
    for name, r in results.items():
        if name.startswith(("r =", "τ =", "K =")):
            lines.append(row(name, r))
    return "\n".join(lines)


def figure(results: dict[str, Any], path: Path) -> None:
    """KLD, SIM, NSS and gesture AA against r, τ and K (the paper's Fig.-style study)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    name = FULL
    base = next(iter(results[name]["seeds"].values()))  # the first seed's, as the study's
    studies: list[tuple[str, list[tuple[float, str]]]] = [
        ("r (px at 448)", [(r, name if r == 60.0 else f"r = {r:g} px") for r in R_AT_448]),
        ("τ (cosine)", [(t, name if t == 0.9 else f"τ = {t:g}") for t in TAUS]),
        ("K", [(k, name if k == 3 else f"K = {k}") for k in KS])]
    fig, axes = plt.subplots(4, 3, figsize=(11, 10), sharex="col")
    for j, (label, points) in enumerate(studies):
        have = [(x, base if run == name else results[run]) for x, run in points
                if run in results]
        xs = [x for x, _ in have]
        for i, (metric, get) in enumerate((("KLD ↓", lambda r: r["fine"]["KLD"]),
                                           ("SIM ↑", lambda r: r["fine"]["SIM"]),
                                           ("NSS ↑", lambda r: r["fine"]["NSS"]),
                                           ("gesture AA %", lambda r: 100 * r["gesture_aa"]))):
            ax = axes[i, j]
            ax.plot(xs, [get(r) for _, r in have], "o-")
            ax.axhline(get(base), color="grey", lw=0.5)
            if j == 0:
                ax.set_ylabel(metric)
            if i == 3:
                ax.set_xlabel(label)
    fig.suptitle("GAAF-Dex on synthetic data (the defaults): the fine ROI "
                 "radius r, FuncExtract's τ, PartSelect's K")
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, help="keep data, cache and runs here")
    parser.add_argument("--per-pair", type=int, default=8)
    parser.add_argument("--epochs", type=int, default=5)
    parser.add_argument("--image-size", type=int, default=224)
    parser.add_argument("--resize", type=int, default=256)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1],
                        help="training seeds of the headline runs (the rest: the first)")
    parser.add_argument("--only", nargs="*", help="runs whose name contains one of these")
    parser.add_argument("--headline", action="store_true", help="only the headline runs")
    parser.add_argument("--figure", type=Path, default=Path("docs/ablation.png"))
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        results = run_all(work, per_pair=args.per_pair, epochs=args.epochs,
                          image_size=args.image_size, resize=args.resize,
                          seeds=tuple(args.seeds), only=args.only,
                          headline_only=args.headline)
    print()
    print(tables(results))
    print(f"\n{len(results)} runs in {(time.perf_counter() - t0) / 60:.1f} min "
          f"({args.per_pair} per pair, {args.epochs} epochs, {args.resize} → "
          f"{args.image_size})")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    if FULL in results and any(n.startswith(("r =", "τ =", "K =")) for n in results):
        figure(results, args.figure)
        print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
