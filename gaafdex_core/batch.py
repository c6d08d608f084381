"""Proposals for a whole folder: every capture × task, the model loaded once, the backbone run
once per image it sees (the :class:`~gaafdex_core.predict.Predictor`'s feature LRU), images
batched, post-processing in parallel, each item written atomically, resumable, shardable.

Output layout (what ``gaafdex-review --proposals DIR`` reads)::

    DIR/<capture_id>/<task>.json        the proposal (GraspProposal's JSON, with its checkpoint)
    DIR/<capture_id>/<task>.heat.png    its fine heatmap, 16-bit grayscale (0…65535 = 0…1)

An item is done when its JSON reads, names the same checkpoint (weights hash) and records the
SHA-256 of the heatmap beside it: the heatmap is written first and the JSON last, each
atomically, so a killed run leaves no item half-written, an item mixed from two runs or
broken after the fact (a truncated PNG, a JSON cut short) is proposed again, and a rerun
skips exactly the finished ones. Shards: capture ``i`` (in sorted
order) belongs to rank ``i mod N``; items are separate files, so shards merge by construction.
Every item is proposed as the app's defaults propose it: the object chosen by the model
(``auto``), the capture's tool when it goes with the task.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gaafdex_core.capture import RGBDCapture, import_capture, is_capture_folder
from gaafdex_core.errors import InputError
from gaafdex_core.io import atomic_write_bytes, encode_image, read_heatmap, read_json, write_json
from gaafdex_core.objects import SceneObjects, Target, objects_or_none
from gaafdex_core.proposal import GraspProposal, check_pixels
from gaafdex_core.taxonomy import check_task, gesture_for

if TYPE_CHECKING:
    from gaafdex_core.predict import Predictor


def capture_folders(paths: Sequence[Path]) -> list[Path]:
    """The capture folders named, or inside the folders named (sorted, one level down)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if is_capture_folder(p):
            out.append(p)
        elif p.is_dir():
            out += sorted(q for q in p.iterdir() if q.is_dir() and is_capture_folder(q))
        else:
            raise InputError(p, None, "a capture folder or a folder of them", "neither")
    if not out:
        raise InputError(None, "captures", "at least one capture folder", [str(p) for p in paths])
    return out


def parse_shard(text: str) -> tuple[int, int]:
    """``K/N`` (0 ≤ K < N) as (K, N)."""
    k, sep, n = text.partition("/")
    try:
        rank, world = int(k), int(n)
    except ValueError:
        raise InputError(None, "--shard", "K/N with 0 ≤ K < N", text) from None
    if not sep or not 0 <= rank < world:
        raise InputError(None, "--shard", "K/N with 0 ≤ K < N", text)
    return rank, world


def item_paths(out: Path, capture_id: str, task: str) -> tuple[Path, Path]:
    """The proposal JSON and heatmap PNG of one capture × task."""
    return out / capture_id / f"{task}.json", out / capture_id / f"{task}.heat.png"


def write_heat16(path: Path, heat: np.ndarray) -> str:
    """A heatmap in [0, 1] as a 16-bit grayscale PNG (precision 1.5e-5), atomically; returns
    the SHA-256 of the bytes written (what the item's JSON records)."""
    u16 = np.round(np.clip(np.nan_to_num(heat), 0, 1) * 65535).astype(np.uint16)
    data = encode_image(u16)
    atomic_write_bytes(path, data)
    return hashlib.sha256(data).hexdigest()


def _check_item(js: Path, png: Path, size: tuple[int, int] | None) -> GraspProposal:
    """The item's proposal, checked field by field (its pixels inside a ``(width, height)``
    image when ``size`` is given), and its heatmap the one it was written with (the JSON's
    ``heatmap_sha256``): an :class:`InputError` otherwise."""
    obj = read_json(js)
    prop = GraspProposal.from_json(obj, source=str(js))
    if size is not None:
        check_pixels([list(prop.grasp.contact_pixel)], str(js), "grasp.contact_pixel", size)
        check_pixels(prop.top_pixels, str(js), "top_pixels", size)
    want = obj.get("heatmap_sha256")
    try:
        have = hashlib.sha256(png.read_bytes()).hexdigest()
    except OSError as err:
        raise InputError(png, None, "the item's heatmap", err.strerror or str(err)) from None
    if want != have:
        raise InputError(png, "heatmap_sha256", f"the heatmap {js.name} was written with",
                         "another one (a run stopped between the two files, or a file "
                         "changed after)" if want else "a proposal that names none")
    return prop


def read_item(out: Path, capture_id: str, task: str, size: tuple[int, int] | None = None
              ) -> tuple[GraspProposal, np.ndarray] | None:
    """A finished item (None when it is not there); a broken or mixed one, or one whose
    pixels lie outside a ``(width, height)`` image, is an :class:`InputError` naming the
    file and field."""
    js, png = item_paths(out, capture_id, task)
    if not js.exists() or not png.exists():
        return None
    prop = _check_item(js, png, size)
    heat = read_heatmap(png)
    if size is not None and heat.shape != (size[1], size[0]):
        raise InputError(png, None, f"a {size[0]}×{size[1]} heatmap (the capture's size)",
                         f"{heat.shape[1]}×{heat.shape[0]}")
    return prop, heat


def item_done(out: Path, capture_id: str, task: str, checkpoint: str,
              size: tuple[int, int] | None = None) -> bool:
    """Whether an item is finished by this checkpoint: its JSON reads (its pixels inside the
    image), names the checkpoint, and its heatmap is the one written with it (anything else
    is proposed again)."""
    js, png = item_paths(out, capture_id, task)
    if not (js.exists() and png.exists()):
        return False
    try:
        return _check_item(js, png, size).checkpoint == checkpoint
    except InputError:
        return False


@dataclass
class BatchSummary:
    """What a run did."""

    written: int = 0
    skipped: int = 0
    failed: dict[str, str] = field(default_factory=dict)
    captures: int = 0
    seconds: float = 0.0
    backbone_images: int = 0

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return {"written": self.written, "skipped": self.skipped, "failed": self.failed,
                "captures": self.captures, "seconds": self.seconds,
                "backbone_images": self.backbone_images}


def predict_folder(predictor: Predictor, captures: Sequence[Path], tasks: Sequence[str],
                   out: Path, *, batch_size: int = 4, workers: int = 1,
                   shard: tuple[int, int] = (0, 1), progress: bool = True) -> BatchSummary:
    """Propose every capture × task of this shard into ``out`` (see the module docstring)."""
    for t in tasks:
        check_task(t, field="--tasks")
    rank, world = shard
    mine = [c for i, c in enumerate(captures) if i % world == rank]
    summary = BatchSummary(captures=len(mine))
    t0, images0 = time.perf_counter(), predictor.backbone_images
    version = predictor.version
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(mine) * len(tasks), unit="item", desc=f"predict {rank}/{world}")
    pool = ThreadPoolExecutor(max(1, workers))
    try:
        for s in range(0, len(mine), batch_size):
            chunk = []
            for folder in mine[s:s + batch_size]:
                try:
                    cap = import_capture(folder)
                except InputError as err:
                    for t in tasks:
                        summary.failed[f"{folder.name}/{t}"] = str(err)
                    continue
                size = (cap.width, cap.height)
                todo = [t for t in tasks
                        if not item_done(out, cap.capture_id, t, version, size)]
                summary.skipped += len(tasks) - len(todo)
                if bar is not None:
                    bar.update(len(tasks) - len(todo))
                if todo:
                    chunk.append((cap, objects_or_none(cap), todo))
            # one backbone batch for every image the chunk's items will look at
            images = [im for cap, objs, _ in chunk for im in predictor.target_images(
                cap, [Target.of(o) for o in objs.objects] or [Target()])]
            predictor.features(images)
            jobs = []
            for cap, objs, todo in chunk:
                for task in todo:
                    tool = cap.tool if cap.tool and gesture_for(task, cap.tool) is not None \
                        else None
                    jobs.append(pool.submit(_one, predictor, cap, objs, task, tool, out,
                                            version))
            for job in jobs:
                key, why = job.result()
                if why is None:
                    summary.written += 1
                else:
                    summary.failed[key] = why
                if bar is not None:
                    bar.update(1)
    finally:
        pool.shutdown(wait=True)
        if bar is not None:
            bar.close()
    summary.seconds = time.perf_counter() - t0
    summary.backbone_images = predictor.backbone_images - images0
    return summary


def _one(predictor: Predictor, cap: RGBDCapture, objs: SceneObjects, task: str,
         tool: str | None, out: Path, version: str) -> tuple[str, str | None]:
    key = f"{cap.capture_id}/{task}"
    try:
        proposal, maps = predictor.predict(cap, task, objects=objs, tool=tool)
    except InputError as err:
        return key, str(err)
    proposal.checkpoint = version
    write_item(out, proposal, maps["fine"])
    return key, None


def batch_confidences(out: Path) -> dict[tuple[str, str], tuple[float, str | None]]:
    """(capture id, task) → (confidence, its weakest part's words) of every item of a batch
    folder that has one (its probability only is read here: a whole item is checked when it
    is opened); items without one, or unreadable, are left out."""
    import json

    found: dict[tuple[str, str], tuple[float, str | None]] = {}
    for js in sorted(Path(out).glob("*/*.json")):
        try:
            obj = json.loads(js.read_text())
            conf = obj["confidence"]
            prob, why = conf["probability"], conf.get("why")
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if (isinstance(prob, int | float) and not isinstance(prob, bool) and 0.0 <= prob <= 1.0
                and isinstance(obj.get("capture_id"), str)):
            found[(obj["capture_id"], js.stem)] = (float(prob),
                                                    why if isinstance(why, str) else None)
    return found


def write_item(out: Path, proposal: GraspProposal, heat: np.ndarray) -> None:
    """One item: the heatmap first, then the JSON that says it is done (with the heatmap's
    SHA-256), each atomically."""
    js, png = item_paths(out, proposal.capture_id, proposal.task)
    digest = write_heat16(png, heat)
    write_json(js, dict(proposal.to_json(), heatmap_sha256=digest))

