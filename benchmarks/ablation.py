"""Benchmark: the paper's ablations and hyper-parameter study, reproduced on synthetic data.

``python benchmarks/ablation.py [--per-pair 8] [--epochs 5] [--figure docs/ablation.png]``
trains GAAF-Dex at the paper's defaults (TrainConfig) on a reduced synthetic benchmark and
changes one thing per run: w/o PartSelect (the plain CAM prototype), w/o the concentration
loss (λc = 0), L_cos in the projected space (ours), all of our departures at once
(``OUR_RECIPE`` but the image size); "w/o the fine branch" is the coarse map of the full run
(LOCATE-style). Then the study of the fine ROI radius r, FuncExtract's τ and PartSelect's K,
which act only through L_cos: with the paper's frozen keys L_cos stays at zero on our data
(every cosine is above 1 − α), so the study is run where it acts, in the projected space.
Each run is scored on the dataset's own test split by the published protocol (both maps at
the crop size): KLD/SIM/NSS and gesture AA. A run whose ``best`` checkpoint is already in
``--work`` with the same settings is not trained again.

Reduced, and stated: images at 256 → random 224 crops (not 512 → 448), ``--per-pair``
images per task–tool pair and split, ``--epochs`` epochs, one seed; r is given in pixels at
448 and scaled to the reduced input. One shared feature cache, so the backbone runs once.
Prints the tables (Markdown) and writes the figure (r, τ, K against KLD/SIM/NSS and AA).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from gaafdex_core.data.synth.dataset import generate_dataset
from gaafdex_core.evaluate import evaluate
from gaafdex_core.model.config import OUR_RECIPE, TrainConfig
from gaafdex_core.train import train

R_AT_448 = (15.0, 30.0, 60.0, 120.0)
TAUS = (0.7, 0.9, 0.99)
KS = (2, 3, 5)


FULL, PROJECTED = "full (the paper's defaults)", "L_cos in the projected space"
ADAMW = "AdamW, lr 5e-4, weight decay 1e-4 (ours)"


def runs(scale: float) -> dict[str, dict[str, Any]]:
    """Each run's changes to the paper's defaults (r scaled from 448 to the input)."""
    ours = {k: v for k, v in OUR_RECIPE.items() if k not in ("image_size", "resize")}  # r: at 224
    study = {"proto_space": "projected"}
    adamw = {k: OUR_RECIPE[k] for k in ("optimizer", "lr", "weight_decay")}
    out: dict[str, dict[str, Any]] = {
        FULL: {},
        "w/o PartSelect (CAM prototype)": {"part_select": "cam"},
        "w/o concentration loss": {"lam": 0.0},
        PROJECTED: study,
        ADAMW: adamw,
        f"{PROJECTED} + AdamW": {**study, **adamw},
        "ours (every departure)": ours,
    }
    for r in R_AT_448:
        if r != 60.0:
            out[f"r = {r:g} px"] = {**study, "roi_radius_px": r * scale}
    for tau in TAUS:
        if tau != 0.9:
            out[f"τ = {tau:g}"] = {**study, "tau": tau}
    for k in KS:
        if k != 3:
            out[f"K = {k}"] = {**study, "kmeans_k": k}
    return out


def run_all(work: Path, *, per_pair: int, epochs: int, image_size: int, resize: int,
            only: list[str] | None = None) -> dict[str, Any]:
    """Generate the data once, train and evaluate every run; returns the results."""
    data = work / "data"
    if not (data / "synth.json").exists():
        generate_dataset(data, per_pair=per_pair, seed=0, progress=False)
    scale = image_size / 448
    results: dict[str, Any] = {}
    for name, change in runs(scale).items():
        if only and not any(o in name for o in only):
            continue
        t0 = time.perf_counter()
        folder = work / "runs" / "".join(c if c.isalnum() else "_" for c in name)
        settings = {"image_size": image_size, "resize": resize, "epochs": epochs,
                    "val_every": max(2, min(10, per_pair // 2)), "roi_radius_px": 60.0 * scale,
                    "bf16": False, "progress": False, **change}
        cfg = TrainConfig(data=str(data), out=str(folder), cache=str(work / "cache"),
                          **settings)
        done = folder / "best.json"
        if not (done.exists() and json.loads(done.read_text()).get("train_config")
                == asdict(cfg) and len(list(folder.glob("epoch_*.json"))) == epochs):
            train(cfg)
        r = evaluate(data, folder / "best", latency_runs=1)
        results[name] = {"change": change, "fine": r["fine"], "coarse": r["coarse_only_baseline"],
                         "prior": r["centred_prior_baseline"],
                         "gesture_aa": r["gesture_accuracy"]["aa"],
                         "seconds": time.perf_counter() - t0}
        print(f"{name}: fine KLD {r['fine']['KLD']:.3f}, AA "
              f"{100 * r['gesture_accuracy']['aa']:.1f} % ({results[name]['seconds']:.0f} s)",
              flush=True)
    return results


def tables(results: dict[str, Any]) -> str:
    """The ablation table and the r / τ / K study, as Markdown."""
    def row(name: str, m: dict, aa: float) -> str:
        return (f"| {name} | {m['KLD']:.3f} | {m['SIM']:.3f} | {m['NSS']:.3f} | "
                f"{100 * aa:.1f} |")

    head = ["| run | KLD ↓ | SIM ↑ | NSS ↑ | gesture AA % |", "| --- | --- | --- | --- | --- |"]
    lines = ["Ablations (fine map unless said):", "", *head]
    full = results.get(FULL)
    for name, r in results.items():
        if name.startswith(("r =", "τ =", "K =")):
            continue
        lines.append(row(name, r["fine"], r["gesture_aa"]))
        if r is full:
            lines.append(row("w/o the fine branch (its coarse map)", r["coarse"],
                             r["gesture_aa"]))
            lines.append(row("centred Gaussian prior", r["prior"], float("nan")))
    lines += ["", "Hyper-parameters, with L_cos in the projected space (its base run: r = 60 "
              "px at 448, τ = 0.9, K = 3):", "", *head]
    if PROJECTED in results:
        lines.append(row(f"{PROJECTED} (base)", results[PROJECTED]["fine"],
                         results[PROJECTED]["gesture_aa"]))
    for name, r in results.items():
        if name.startswith(("r =", "τ =", "K =")):
            lines.append(row(name, r["fine"], r["gesture_aa"]))
    return "\n".join(lines)


def figure(results: dict[str, Any], path: Path) -> None:
    """KLD, SIM, NSS and gesture AA against r, τ and K (the paper's Fig.-style study)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    name = PROJECTED
    base = results[name]
    studies = [("r (px at 448)", [(r, name if r == 60.0 else f"r = {r:g} px") for r in R_AT_448]),
               ("τ (cosine)", [(t, name if t == 0.9 else f"τ = {t:g}") for t in TAUS]),
               ("K", [(k, name if k == 3 else f"K = {k}") for k in KS])]
    fig, axes = plt.subplots(4, 3, figsize=(11, 10), sharex="col")
    for j, (label, points) in enumerate(studies):
        have = [(x, results[run]) for x, run in points if run in results]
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
    fig.suptitle("GAAF-Dex on synthetic data (L_cos in the projected space): the fine ROI "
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
    parser.add_argument("--only", nargs="*", help="runs whose name contains one of these")
    parser.add_argument("--figure", type=Path, default=Path("docs/ablation.png"))
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        results = run_all(work, per_pair=args.per_pair, epochs=args.epochs,
                          image_size=args.image_size, resize=args.resize, only=args.only)
    print()
    print(tables(results))
    print(f"\n{len(results)} runs in {(time.perf_counter() - t0) / 60:.1f} min "
          f"({args.per_pair} per pair, {args.epochs} epochs, {args.resize} → "
          f"{args.image_size})")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    if PROJECTED in results:
        figure(results, args.figure)
        print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
