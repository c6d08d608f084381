"""The real validation (``gaafdex evaluate --real``): the model on the annotated real images of
:mod:`gaafdex_core.data.real`, per image × tool × task, in two modes, scored per source and per
tool.

- ``box``: the model on the tool's annotated box (as ``--box``): is the contact on the
  region, the map's KLD / SIM / NSS against the dense GT (both cut to the crop the model
  sees, ``gt-size`` protocol), is the model's own gesture the pair's.
- ``auto``: every annotated object of the image a candidate (the tools and the others), the
  best for the task chosen by the heads' task score on each crop ("task only"), and, when
  the predictor has a tool classifier, the one most likely to be the named tool ("tool
  named", :mod:`gaafdex_core.model.tool_id`): is the tool's the one chosen, is the contact
  on the region. Single-object images choose trivially: the choice is reported over the
  multi-object ones.

Most of these images have no depth, so the contact is the fine map's peak (with depth the
post-processing's contact lies within 6 px of it on every real capture measured,
docs/objects.md). The images are real_adapt's: they may be trained, tuned and chosen on;
a source trained on is scored with the others held out (``leave_one_source_out``).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gaafdex_core.capture import CameraIntrinsics, RGBDCapture
from gaafdex_core.capture.rgbd import safe_capture_id
from gaafdex_core.data.real import RealImage, dense_gt, load_real_annotations, region_mask
from gaafdex_core.io import read_color
from gaafdex_core.metrics import score_maps
from gaafdex_core.objects import Target, crop_map
from gaafdex_core.taxonomy import gesture_for

if TYPE_CHECKING:
    from gaafdex_core.predict import Predictor


def image_capture(image: RealImage, shared: str | Path) -> RGBDCapture:
    """An annotated image as a capture without depth (a nominal camera: only the image is
    used)."""
    rgb = read_color(image.path(shared), expect_size=image.size)
    w, h = image.size
    intr = CameraIntrinsics(w, h, float(max(w, h)), float(max(w, h)), w / 2, h / 2)
    return RGBDCapture(rgb, np.full((h, w), np.nan, np.float32), intr,
                       capture_id=safe_capture_id(image.id), source=str(image.path(shared)))


def peak(heat: np.ndarray) -> tuple[int, int]:
    """The (u, v) of a map's maximum."""
    v, u = np.unravel_index(int(np.argmax(heat)), heat.shape)
    return int(u), int(v)


def evaluate_images(predictor: Predictor, images: Sequence[RealImage], shared: str | Path
                    ) -> list[dict[str, Any]]:
    """One row per image × tool × task (see the module docstring)."""
    rows = []
    for im in images:
        cap = image_capture(im, shared)
        boxes = [o.box for o in im.objects] + [b for _, b in im.others]
        targets = [Target.from_box(list(b), cap) for b in boxes]
        classifier = predictor.tool_classifier if predictor.choose_by == "tool" else None
        emb = (predictor.embeddings(predictor.target_images(cap, targets))
               if classifier is not None else None)
        for k, obj in enumerate(im.objects):
            for task, region in obj.regions.items():
                maps = predictor.target_maps(cap, task, targets)
                mask = region_mask(region, im.size)
                mine = maps[k]
                u, v = peak(mine["fine"])
                crop = predictor.crop(targets[k])
                gt = dense_gt(region, im.size)
                score = score_maps([crop_map(mine["fine"], crop)], [crop_map(gt, crop)],
                                   protocol="gt-size")
                chosen = int(np.argmax([float(m["task_score"]) for m in maps]))
                au, av = peak(maps[chosen]["fine"])
                named = chosen  # with the tool named: P(tool) × the task score
                if classifier is not None and emb is not None:
                    named = int(np.argmax(classifier.tool_scores(emb, obj.tool) * np.array(
                        [float(m["task_score"]) for m in maps])))
                nu, nv = peak(maps[named]["fine"])
                rows.append({
                    "image": im.id, "source": im.source, "tool": obj.tool, "task": task,
                    "instance": obj.instance, "candidates": len(targets),
                    "box_contact": [u, v], "box_hit": bool(mask[v, u]),
                    "KLD": score["KLD"], "SIM": score["SIM"], "NSS": score["NSS"],
                    "gesture": int(np.argmax(mine["gesture_scores"])),
                    "gesture_ok": int(np.argmax(mine["gesture_scores"]))
                    == gesture_for(task, obj.tool),
                    "auto_chosen": chosen, "auto_choice_ok": chosen == k,
                    "auto_contact": [au, av], "auto_hit": bool(mask[av, au]),
                    "named_chosen": named, "named_choice_ok": named == k,
                    "named_hit": bool(mask[nv, nu])})
    return rows


def summarise(rows: Sequence[dict[str, Any]], by: str | None = None) -> dict[str, dict[str, Any]]:
    """Rates and means over rows, overall (``by`` None) or per value of a row field."""
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        groups["all" if by is None else str(r[by])].append(r)
    out = {}
    for key, rs in sorted(groups.items()):
        multi = [r for r in rs if r["candidates"] > 1]

        def rate(name: str, of: Sequence[dict[str, Any]]) -> float | None:
            return float(np.mean([r[name] for r in of])) if of else None
        finite = [r for r in rs if np.isfinite(r["KLD"])]
        out[key] = {"cases": len(rs), "box_hit": rate("box_hit", rs),
                    "gesture_ok": rate("gesture_ok", rs),
                    "auto_hit": rate("auto_hit", rs),
                    "auto_choice_ok": rate("auto_choice_ok", rs),
                    "multi_object_cases": len(multi),
                    "auto_choice_ok_multi": rate("auto_choice_ok", multi),
                    "named_hit": rate("named_hit", rs),
                    "named_choice_ok_multi": rate("named_choice_ok", multi),
                    "KLD": float(np.mean([r["KLD"] for r in finite])) if finite else None,
                    "SIM": float(np.mean([r["SIM"] for r in finite])) if finite else None,
                    "NSS": float(np.mean([r["NSS"] for r in finite])) if finite else None}
    return out


def evaluate_real(annotations: str | Path, shared: str | Path,
                  checkpoint: str | Path | None = None, *, device: str = "cpu",
                  predictor: Predictor | None = None,
                  sources: Sequence[str] | None = None) -> dict[str, Any]:
    """The real validation of a checkpoint (default: the demo one) on the annotations (only
    ``sources``, when given): the rows, and summaries overall, per source and per tool."""
    from gaafdex_core.errors import InputError

    images = load_real_annotations(annotations, shared)
    if sources:
        known = sorted({im.source for im in images})
        unknown = sorted(set(sources) - set(known))
        if unknown:
            raise InputError(annotations, "--sources", f"sources among {', '.join(known)}",
                             unknown)
        images = [im for im in images if im.source in sources]
    if predictor is None:
        from gaafdex_core.predict import Predictor

        predictor = Predictor(checkpoint, device=device)
    rows = evaluate_images(predictor, images, shared)
    classifier = predictor.tool_classifier if predictor.choose_by == "tool" else None
    seen = sorted({im.source for im in images} & set(classifier.sources if classifier else ()))
    return {"annotations": str(annotations), "checkpoint": predictor.version,
            "tool_classifier_in_sample": seen,
            "images": len(images), "rows": rows, "overall": summarise(rows)["all"],
            "per_source": summarise(rows, "source"), "per_tool": summarise(rows, "tool")}


def format_real(result: dict[str, Any]) -> str:
    """The summaries as Markdown tables."""
    def pct(x: float | None) -> str:
        return "–" if x is None else f"{100 * x:.0f} %"

    def num(x: float | None) -> str:
        return "–" if x is None else f"{x:.3f}"
    lines = [f"real validation: {result['images']} images, {len(result['rows'])} cases, "
             f"checkpoint {result['checkpoint']}", ""]
    if result.get("tool_classifier_in_sample"):
        lines += [f"note: the tool classifier was fitted on crops of "
                  f"{', '.join(result['tool_classifier_in_sample'])}: its 'tool named' "
                  "columns are in-sample there (held-out figures: benchmarks/tool_id.py)", ""]
    head = ("| {} | cases | contact on region (box) | KLD | SIM | NSS | gesture | object chosen, "
            "task only (multi-object) | … tool named | contact on region, task only | … tool "
            "named |")
    for title, table in (("all", {"all": result["overall"]}), ("source", result["per_source"]),
                         ("tool", result["per_tool"])):
        lines += [head.format(title), "| --- " * 11 + "|"]
        for key, s in table.items():
            lines.append(f"| {key} | {s['cases']} | {pct(s['box_hit'])} | {num(s['KLD'])} | "
                         f"{num(s['SIM'])} | {num(s['NSS'])} | {pct(s['gesture_ok'])} | "
                         f"{pct(s['auto_choice_ok_multi'])} ({s['multi_object_cases']}) | "
                         f"{pct(s['named_choice_ok_multi'])} | {pct(s['auto_hit'])} | "
                         f"{pct(s['named_hit'])} |")
        lines.append("")
    return "\n".join(lines)
