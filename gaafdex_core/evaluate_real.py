"""The real validation (``gaafdex evaluate --real``): the model on the annotated real images of
:mod:`gaafdex_core.data.real`, per image × tool × task, in two modes, scored per source and per
tool.

- ``box``: the model on the tool's annotated box (as ``--box``): is the contact on the
  region, the map's KLD / SIM / NSS against the dense GT (both cut to the crop the model
  sees, ``gt-size`` protocol), is the model's own gesture the pair's.
- ``auto``: every annotated object of the image a candidate (the tools and the others), the
  best for the task chosen by the heads' task score on each crop ("task only"), and, when
  the predictor has a tool classifier, the one most likely to be the named tool ("tool
  named", :mod:`gaafdex_core.model.tool_id`): is a tool of that kind the one chosen (any
  instance: several bottles are each "the bottle"), is the contact on that one's region.
  Single-object images choose trivially: the choice is reported over the multi-object ones,
  and an image's several instances of one tool are one choice case (they ask the same
  question: four bottles in one image are one "find the bottle" per task, not four).

Most of these images have no depth, so the contact is the fine map's peak (with depth the
post-processing's contact lies within 6 px of it on every real capture measured,
docs/objects.md). Images with depth are also run as ``gaafdex predict --tool`` runs: the
candidates of ``gaafdex objects`` (is the tool among them: candidate recall, box IoU ≥
:data:`RECALL_IOU`), the one chosen, and the post-processing's contact. The images are
real_adapt's: they may be trained, tuned and chosen on; a source trained on is scored with
the others held out (``leave_one_source_out``). With a part memory
(:mod:`gaafdex_core.model.part_memory`) the box and tool-named maps are the memory's where it
holds the tool and task, as prediction's are.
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
from gaafdex_core.io import read_color, read_depth_png
from gaafdex_core.metrics import score_maps
from gaafdex_core.objects import Target, crop_map, find_objects
from gaafdex_core.taxonomy import gesture_for

if TYPE_CHECKING:
    from gaafdex_core.predict import Predictor

#: a candidate is the annotated tool when their boxes overlap this much
RECALL_IOU = 0.5
#: what a choice with no box answers: an image's several instances of a tool ask it once
QUESTION = ("image", "tool", "task")


def image_capture(image: RealImage, shared: str | Path) -> RGBDCapture:
    """An annotated image as a capture: with its depth and camera where it has them, else
    without depth (a nominal camera: only the image is used)."""
    rgb = read_color(image.path(shared), expect_size=image.size)
    w, h = image.size
    if image.depth is None:
        intr = CameraIntrinsics(w, h, float(max(w, h)), float(max(w, h)), w / 2, h / 2)
        depth = np.full((h, w), np.nan, np.float32)
    else:
        intr = CameraIntrinsics(w, h, *image.depth.intrinsics)
        path = Path(shared) / image.depth.file
        depth = (read_depth_npy(path, (h, w)) if image.depth.depth_scale is None
                 else read_depth_png(path, image.depth.depth_scale, expect_size=(w, h)))
    return RGBDCapture(rgb, depth, intr, capture_id=safe_capture_id(image.id),
                       source=str(image.path(shared)))


def read_depth_npy(path: Path, shape: tuple[int, int]) -> np.ndarray:
    """An H×W (or H×W×1) ``.npy`` of metres as float32, none where ≤ 0 or not finite (never
    unpickled: object arrays are refused)."""
    from gaafdex_core.errors import InputError

    try:
        raw = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as err:
        raise InputError(path, "depth", "a .npy of numbers", str(err)) from None
    if raw.ndim == 3 and raw.shape[2] == 1:
        raw = raw[:, :, 0]
    if raw.shape != shape or raw.dtype.kind not in "iuf":
        raise InputError(path, "depth", f"{shape[1]}×{shape[0]} numbers (metres)",
                         f"{raw.dtype} of shape {raw.shape}")
    depth = raw.astype(np.float32)
    depth[~(np.isfinite(depth) & (depth > 0))] = np.nan
    return depth


def iou(a: Sequence[int], b: Sequence[int]) -> float:
    """Intersection over union of two boxes (u0, v0, u1, v1)."""
    iw = max(0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0, min(a[3], b[3]) - max(a[1], b[1]))
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - iw * ih
    return iw * ih / union if union else 0.0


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
        classifier = predictor.tool_classifier if predictor.classifies_tools else None
        by_tool = predictor.tool_classifier if predictor.gesture_from == "tool" else None
        emb = (predictor.embeddings(predictor.tool_images(cap, targets))
               if classifier is not None or by_tool is not None else None)
        found = find_objects(cap) if im.depth is not None else None
        task_maps: dict[str, list[dict[str, Any]]] = {}  # every candidate's, per task
        proposals: dict[tuple[str, str], Any] = {}  # the pipeline's, per task and tool
        for k, obj in enumerate(im.objects):
            recall = None if found is None else max(
                (iou(o.box, obj.box) for o in found.objects), default=0.0) >= RECALL_IOU
            for task, region in obj.regions.items():
                if task not in task_maps:
                    task_maps[task] = predictor.target_maps(cap, task, targets)
                maps = task_maps[task]
                cand: dict[str, Any] = {"candidate_recall": recall}
                if found is not None and found.objects:  # the pipeline itself, as predict
                    if (task, obj.tool) not in proposals:
                        proposals[task, obj.tool] = predictor.predict(
                            cap, task, objects=found, tool=obj.tool)[0]
                    proposal = proposals[task, obj.tool]
                    ok, hit = proposal_outcome(im, obj.tool, task, proposal)
                    cand.update(candidates_found=len(found.objects), cand_choice_ok=ok,
                                cand_contact=list(proposal.grasp.contact_pixel), cand_hit=hit)
                mask = region_mask(region, im.size)
                mine = maps[k]
                fine = _fine(predictor, cap, targets[k], obj.tool, task, mine)
                u, v = peak(fine)
                gid = int(np.argmax(mine["gesture_scores"]))  # the heads', or the tool's
                told = None if by_tool is None or emb is None else by_tool.task_gesture(
                    emb[k], task)
                gid = gid if told is None else told[0]
                crop = predictor.crop(targets[k])
                gt = dense_gt(region, im.size)
                score = score_maps([crop_map(fine, crop)], [crop_map(gt, crop)],
                                   protocol="gt-size")
                chosen = int(np.argmax([float(m["task_score"]) for m in maps]))
                au, av = peak(maps[chosen]["fine"])
                # with the tool named: the predictor's rule (choose_by), as predict
                choice = predictor.choice_scores(
                    [float(m["task_score"]) for m in maps],
                    None if classifier is None or emb is None
                    else classifier.tool_scores(emb, obj.tool))
                named = int(np.argmax(choice))
                named_fine = _fine(predictor, cap, targets[named], obj.tool, task, maps[named])
                nu, nv = peak(named_fine)
                auto_ok, auto_hit = _same_tool(im, obj.tool, task, chosen, (au, av))
                named_ok, named_hit = _same_tool(im, obj.tool, task, named, (nu, nv))
                rows.append({
                    "image": im.id, "source": im.source, "tool": obj.tool, "task": task,
                    "object": k, "instance": obj.instance, "candidates": len(targets),
                    "box_contact": [u, v], "box_hit": bool(mask[v, u]),
                    "KLD": score["KLD"], "SIM": score["SIM"], "NSS": score["NSS"],
                    "gesture": gid, "gesture_ok": gid == gesture_for(task, obj.tool),
                    "auto_chosen": chosen, "auto_choice_ok": auto_ok,
                    "auto_contact": [au, av], "auto_hit": auto_hit,
                    "named_chosen": named, "named_choice_ok": named_ok,
                    "named_hit": named_hit,
                    # the confidence's parts (no depth here: the map, the task, the gesture)
                    "box_parts": _parts(fine, mine, targets[k], [], 0, given=False,
                                        other=_opinion(predictor, cap, targets[k], obj.tool,
                                                       task, mine)),
                    "named_parts": _parts(named_fine, maps[named], targets[named],
                                          list(choice), named, given=True,
                                          other=_opinion(predictor, cap, targets[named],
                                                         obj.tool, task, maps[named])),
                    **cand})
    return rows


def _parts(fine: np.ndarray, maps: dict[str, Any], target: Target, choice: list[float],
           chosen: int, *, given: bool, other: np.ndarray | None = None
           ) -> dict[str, float | None]:
    """The confidence's parts of a map on a target (:mod:`gaafdex_core.confidence`),
    without the depth's: the real images are scored at the map's peak; ``other``: the
    second opinion's map (:func:`_opinion`)."""
    from gaafdex_core.confidence import choice_margin, gesture_parts, map_parts, maps_agree

    gesture = [float(x) for x in maps["gesture_scores"]]
    return {"object_margin": choice_margin(choice, chosen),
            "task_probability": float(maps["task_score"]),
            **map_parts(fine, target.mask, target.box),
            "heat_on_object": float(maps["on_object"]) if "on_object" in maps else None,
            **gesture_parts(gesture, int(np.argmax(gesture)), given=given),
            "maps_agree": maps_agree(fine, other, target.box)}


def _opinion(predictor: Predictor, cap: RGBDCapture, target: Target, tool: str, task: str,
             maps: dict[str, Any]) -> np.ndarray | None:
    """The second opinion on the part that prediction's confidence compares the map with:
    the heads' map where the part memory made the map, else the predictor's own memory's."""
    if predictor.part_memory is not None and predictor.part_memory.has(tool, task):
        return maps["fine"]
    return predictor.memory_map(cap, target, tool, task, predictor.opinion)


def _fine(predictor: Predictor, cap: RGBDCapture, target: Target, tool: str, task: str,
          maps: dict[str, Any]) -> np.ndarray:
    """The fine map prediction would show for a target with the tool named: the part
    memory's where it holds the tool and task, else the heads'."""
    remembered = predictor.memory_map(cap, target, tool, task)
    return maps["fine"] if remembered is None else remembered


def proposal_outcome(im: RealImage, tool: str, task: str, proposal: Any
                     ) -> tuple[bool, bool]:
    """Whether a proposal made with no object given chose a ``tool`` (the annotated object
    its object's box overlaps most is one, with box IoU ≥ :data:`RECALL_IOU`), and whether
    its contact then lies on that object's region for ``task``."""
    box = (proposal.object or {}).get("box") or [0, 0, 0, 0]
    overlap = [iou(box, o.box) for o in im.objects]
    best = int(np.argmax(overlap))
    ok, hit = _same_tool(im, tool, task, best, tuple(proposal.grasp.contact_pixel))
    ok = ok and overlap[best] >= RECALL_IOU
    return ok, ok and hit


def _same_tool(im: RealImage, tool: str, task: str, j: int, contact: tuple[int, int]
               ) -> tuple[bool, bool]:
    """Whether annotated object ``j`` is a ``tool`` (any instance: the named tool was found),
    and whether the contact lies on that instance's region for ``task``."""
    if j >= len(im.objects) or im.objects[j].tool != tool:
        return False, False
    u, v = contact
    return True, bool(region_mask(im.objects[j].regions[task], im.size)[v, u])


def distinct(rows: Sequence[dict[str, Any]], keys: tuple[str, ...]) -> list[dict[str, Any]]:
    """The first row of each distinct value of ``keys`` (rows without a key: each its own);
    ``QUESTION``: one row per image × tool × task, the choice's unit."""
    seen: set[tuple[Any, ...]] = set()
    out = []
    for i, r in enumerate(rows):
        key = tuple(r.get(k, i) for k in keys)
        if key not in seen:
            seen.add(key)
            out.append(r)
    return out


def summarise(rows: Sequence[dict[str, Any]], by: str | None = None) -> dict[str, dict[str, Any]]:
    """Rates and means over rows, overall (``by`` None) or per value of a row field: the box
    columns per case (each instance its own box), the choice columns per distinct image ×
    tool × task, the candidate recall per distinct object."""
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        groups["all" if by is None else str(r[by])].append(r)
    out = {}
    for key, rs in sorted(groups.items()):
        choices = distinct(rs, QUESTION)
        multi = [r for r in choices if r["candidates"] > 1]

        def rate(name: str, of: Sequence[dict[str, Any]]) -> float | None:
            return float(np.mean([r[name] for r in of])) if of else None
        finite = [r for r in rs if np.isfinite(r["KLD"])]
        with_depth = [r for r in rs if r.get("candidate_recall") is not None]
        found = [r for r in distinct(with_depth, QUESTION)
                 if r.get("cand_choice_ok") is not None]
        objects = distinct(with_depth, ("image", "object"))  # recall: each object once
        out[key] = {"cases": len(rs), "box_hit": rate("box_hit", rs),
                    "gesture_ok": rate("gesture_ok", rs),
                    "choice_cases": len(choices),
                    "auto_hit": rate("auto_hit", choices),
                    "auto_choice_ok": rate("auto_choice_ok", choices),
                    "multi_object_cases": len(multi),
                    "auto_choice_ok_multi": rate("auto_choice_ok", multi),
                    "named_hit": rate("named_hit", choices),
                    "named_choice_ok_multi": rate("named_choice_ok", multi),
                    "depth_cases": len(with_depth), "depth_objects": len(objects),
                    "candidate_recall": rate("candidate_recall", objects),
                    "cand_choice_ok": rate("cand_choice_ok", found),
                    "cand_hit": rate("cand_hit", found),
                    "KLD": float(np.mean([r["KLD"] for r in finite])) if finite else None,
                    "SIM": float(np.mean([r["SIM"] for r in finite])) if finite else None,
                    "NSS": float(np.mean([r["NSS"] for r in finite])) if finite else None}
    return out


def evaluate_real(annotations: str | Path, shared: str | Path,
                  checkpoint: str | Path | None = None, *, device: str = "cpu",
                  predictor: Predictor | None = None,
                  sources: Sequence[str] | None = None,
                  part_memory: str | Path | None = None,
                  gesture_from: str = "heads") -> dict[str, Any]:
    """The real validation of a checkpoint (default: the demo one; with ``part_memory``,
    that memory's maps where it holds the pair; ``gesture_from``: the Predictor's) on the
    annotations (only ``sources``, when given): the rows, and summaries overall, per source
    and per tool."""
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

        predictor = Predictor(checkpoint, device=device, part_memory=part_memory,
                              gesture_from=gesture_from)
    rows = evaluate_images(predictor, images, shared)
    classifier = predictor.tool_classifier if predictor.classifies_tools else None
    here = {im.source for im in images}
    seen = sorted(here & set(classifier.sources if classifier else ()))
    memory = predictor.part_memory
    heads = predictor.checkpoint.meta.get("real_sources") or ()
    return {"annotations": str(annotations), "checkpoint": predictor.version,
            "gesture_from": predictor.gesture_from,
            "heads_in_sample": sorted(here & {str(x) for x in heads}),
            "tool_classifier_in_sample": seen,
            "part_memory_in_sample": sorted(here & set(memory.sources if memory else ())),
            "images": len(images), "rows": rows, "overall": summarise(rows)["all"],
            "per_source": summarise(rows, "source"), "per_tool": summarise(rows, "tool")}


def format_real(result: dict[str, Any]) -> str:
    """The summaries as Markdown tables."""
    def pct(x: float | None) -> str:
        return "–" if x is None else f"{100 * x:.0f} %"

    def num(x: float | None) -> str:
        return "–" if x is None else f"{x:.3f}"
    lines = [f"real validation: {result['images']} images, {len(result['rows'])} cases, "
             f"checkpoint {result['checkpoint']}"
             + (", the gesture of the tool classifier's tool" if result.get("gesture_from")
                == "tool" else ""), ""]
    if result.get("tool_classifier_in_sample"):
        lines += [f"note: the tool classifier was fitted on crops of "
                  f"{', '.join(result['tool_classifier_in_sample'])}: its 'tool named' "
                  + ("and gesture " if result.get("gesture_from") == "tool" else "")
                  + "columns are in-sample there (held-out figures: benchmarks/tool_id.py)", ""]
    if result.get("heads_in_sample"):
        lines += [f"note: the checkpoint's heads were fine-tuned on the annotations of "
                  f"{', '.join(result['heads_in_sample'])}: every column is in-sample there "
                  "(held-out figures: benchmarks/real_loop.py --mode loso)", ""]
    if result.get("part_memory_in_sample"):
        lines += [f"note: the part memory holds exemplars of "
                  f"{', '.join(result['part_memory_in_sample'])}: its maps are in-sample there "
                  "(held-out figures: benchmarks/real_loop.py)", ""]
    head = ("| {} | cases | contact on region (box) | KLD | SIM | NSS | gesture | object chosen, "
            "task only (multi-object, distinct) | … tool named | contact on region, task only "
            "(distinct) | … tool named |")
    for title, table in (("all", {"all": result["overall"]}), ("source", result["per_source"]),
                         ("tool", result["per_tool"])):
        lines += [head.format(title), "| --- " * 11 + "|"]
        for key, s in table.items():
            lines.append(f"| {key} | {s['cases']} | {pct(s['box_hit'])} | {num(s['KLD'])} | "
                         f"{num(s['SIM'])} | {num(s['NSS'])} | {pct(s['gesture_ok'])} | "
                         f"{pct(s['auto_choice_ok_multi'])} ({s['multi_object_cases']}) | "
                         f"{pct(s['named_choice_ok_multi'])} | {pct(s['auto_hit'])} "
                         f"({s['choice_cases']}) | {pct(s['named_hit'])} |")
        lines.append("")
    s = result["overall"]
    if s["depth_cases"]:
        lines += [f"with depth ({s['depth_cases']} cases, {s['depth_objects']} objects): the "
                  f"tool among `gaafdex objects`' candidates (box IoU ≥ {RECALL_IOU}) "
                  f"{pct(s['candidate_recall'])} of the objects; "
                  f"`gaafdex predict --tool` chooses it {pct(s['cand_choice_ok'])}, its "
                  f"contact on the region {pct(s['cand_hit'])}", ""]
    return "\n".join(lines)
