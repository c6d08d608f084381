"""The export of a review folder for retraining: one Parquet row per final record (flat
columns), the images and heatmaps in the AGD20K layout (an object's crop where the record was
made on one), COCO keypoints (the functional fingertip), and every record it could not read
named in ``skipped.json`` (see :mod:`gaafdex_core.records` for the layout); and crops
labelled without a review (:func:`export_labelled`) in the same layout, for training."""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.capture.folder import find_color
from gaafdex_core.capture.rgbd import check_capture_id
from gaafdex_core.errors import InputError
from gaafdex_core.io import (
    atomic_write,
    read_color,
    read_heatmap,
    write_heatmap,
    write_image,
    write_json,
)
from gaafdex_core.objects import crop_box, crop_image, crop_map
from gaafdex_core.proposal import Grasp
from gaafdex_core.records import (
    FINAL_STATUSES,
    SCHEMA_VERSION,
    CorrectionRecord,
    ReviewStore,
    arm_of,
    record_id,
    utc_now,
)
from gaafdex_core.taxonomy import check_task, check_tool

COCO_KEYPOINTS = ["functional_fingertip"]


def _capture_color(rec: CorrectionRecord) -> Path | None:
    """The colour image of the record's capture folder, when it is still there."""
    if not rec.capture_path:
        return None
    try:
        return find_color(Path(rec.capture_path))
    except InputError:
        return None


def _copy(src: Path, dst: Path) -> None:
    atomic_write(dst, lambda tmp: shutil.copyfile(src, tmp))


def _grasp_columns(g: Grasp, prefix: str) -> dict[str, Any]:
    """A grasp as flat Parquet columns named like its fields (joints as JSON text, the 4×4
    wrist pose as 16 row-major numbers)."""
    j = g.to_json()
    return {f"{prefix}contact_pixel": j["contact_pixel"],
            f"{prefix}contact_camera": j["contact_camera"],
            f"{prefix}contact_world": j["contact_world"],
            f"{prefix}functional_finger": j["functional_finger"],
            f"{prefix}gesture_id": j["gesture_id"],
            f"{prefix}joints_json": json.dumps(j["joints"]),
            f"{prefix}T_world_hand": [x for r in j["T_world_hand"] for x in r]}


def export(store: ReviewStore, *, out: Path | None = None) -> dict[str, Any]:
    """Write the final records as Parquet (one row per record, flat columns), their images
    and heatmaps in the AGD20K layout, and COCO-keypoint JSON (the functional fingertip of
    each record whose image is exported); returns the paths, the row count, and the records
    that could not be read ({record id: why}, also in ``skipped.json``)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out) if out else store.root / "export"
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    coco_images: list[dict[str, Any]] = []
    coco_annotations: list[dict[str, Any]] = []
    store.unreadable.clear()
    records = store.all()
    skipped = dict(sorted(store.unreadable.items()))  # named, never dropped silently
    for rec in (r for r in records if r.status in FINAL_STATUSES):
        row = {k: v for k, v in rec.to_json().items()
               if k not in ("grasp", "proposed", "object", "arm", "execution",
                            "capture_origin", "confidence")}
        conf = rec.confidence or {}
        row["confidence"], row["confidence_weakest"] = conf.get("probability"), conf.get("weakest")
        row["confidence_json"] = json.dumps(conf) if conf else None
        origin = rec.capture_origin or {}
        row["capture_bag"], row["capture_stamp_ns"] = origin.get("bag"), origin.get("stamp_ns")
        row.update(_grasp_columns(rec.grasp, ""))
        arm = rec.arm or arm_of(rec.grasp)
        row["arm_T_base_flange"] = [x for r in arm["T_base_flange"] for x in r]
        row["arm_ur_pose"], row["arm_ur_pose_approach"] = arm["ur_pose"], arm["ur_pose_approach"]
        ex = rec.execution or {}
        row["execution_result"], row["execution_success"] = ex.get("result"), ex.get("success")
        row["execution_time_to_stable_s"] = ex.get("time_to_stable_s")
        row["execution_json"] = json.dumps(ex) if ex else None
        row.update(_grasp_columns(rec.proposed, "proposed_"))
        obj = rec.object or {}
        crop = crop_box(tuple(obj["box"])) if obj.get("box") else None
        row["object_id"], row["object_box"] = obj.get("id"), obj.get("box")
        row["export_crop"] = list(crop) if crop is not None else None
        sub = Path(rec.task) / (rec.tool or "unknown")
        row["export_heatmap"] = row["export_image"] = None
        color = _capture_color(rec)
        if rec.heatmap_path:
            dst = out / "GT" / sub / f"{rec.capture_id}.png"
            if crop is None:
                _copy(store.root / rec.heatmap_path, dst)
            else:
                write_heatmap(dst, crop_map(read_heatmap(store.root / rec.heatmap_path), crop))
            row["export_heatmap"] = str(dst.relative_to(out))
        if color is not None:
            if crop is None:
                dst = out / "egocentric" / sub / f"{rec.capture_id}{color.suffix}"
                _copy(color, dst)
            else:
                dst = out / "egocentric" / sub / f"{rec.capture_id}.png"
                write_image(dst, crop_image(read_color(color), crop))
            row["export_image"] = str(dst.relative_to(out))
            n = len(coco_images)
            coco_images.append({"id": n, "file_name": row["export_image"],
                                "capture_id": rec.capture_id, "record_id": rec.record_id})
            u, v = rec.grasp.contact_pixel
            if crop is not None:
                u, v = u - crop[0], v - crop[1]
            coco_annotations.append({"id": n, "image_id": n, "category_id": 1,
                                     "keypoints": [u, v, 2], "num_keypoints": 1,
                                     "task": rec.task, "status": rec.status,
                                     "gesture_id": rec.grasp.gesture_id})
        rows.append(row)
    table = (pa.Table.from_pylist(rows) if rows
             else pa.table({"record_id": pa.array([], pa.string()),
                            "schema_version": pa.array([], pa.int64())}))
    table = table.replace_schema_metadata({"gaafdex_schema_version": str(SCHEMA_VERSION)})
    parquet = atomic_write(out / "corrections.parquet", lambda tmp: pq.write_table(table, tmp))
    coco = {"info": {"description": "GAAF-Dex corrected grasps", "date_created": utc_now()},
            "images": coco_images, "annotations": coco_annotations,
            "categories": [{"id": 1, "name": "hand", "keypoints": COCO_KEYPOINTS,
                            "skeleton": []}]}
    coco_path = write_json(out / "keypoints_coco.json", coco)
    skipped_path = write_json(out / "skipped.json", {
        "rows": len(rows), "unreadable": skipped,
        "note": "records that could not be read and are not in this export; they are kept "
                "in records/ (or records/set_aside/) as they were"})
    return {"parquet": parquet, "coco": coco_path, "root": out, "rows": len(rows),
            "skipped": skipped, "skipped_path": skipped_path}


@dataclass(frozen=True)
class LabelledCrop:
    """An image labelled without a review (the real annotations, a registered known tool):
    what the model should say of it for a task, as an exported record says it."""

    capture_id: str
    task: str
    tool: str
    gesture_id: int
    image: np.ndarray  # H×W×3 uint8 RGB: what the model sees (an object's crop)
    heatmap: np.ndarray  # H×W in [0, 1]: where the functional finger goes
    crop: tuple[int, int, int, int] | None = None  # the crop in the source image's pixels
    object_box: tuple[int, int, int, int] | None = None  # the object's box, crop pixels
    source: str = ""  # where the image comes from (a file, a provenance line)
    labelled_by: str = "annotation"


def _source_box(it: LabelledCrop) -> list[int] | None:
    """The object's box in the source image's pixels (the review export's ``object_box``)."""
    if it.object_box is None:
        return None
    du, dv = (it.crop or (0, 0))[:2]
    u0, v0, u1, v1 = it.object_box
    return [u0 + du, v0 + dv, u1 + du, v1 + dv]


def export_labelled(items: Sequence[LabelledCrop], out: str | Path) -> dict[str, Any]:
    """Write labelled crops in the export layout that :class:`~gaafdex_core.data.corrections.
    CorrectionSet` (so ``gaafdex train --corrections`` and ``gaafdex evaluate --corrections``)
    reads: one Parquet row each (status ``corrected``, the operator ``labelled_by``), the
    image under ``egocentric/`` and the heatmap under ``GT/``. Returns the paths and rows."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    seen: set[str] = set()
    for it in items:
        check_capture_id(it.capture_id)
        check_task(it.task)
        check_tool(it.tool, field="tool")
        rid = record_id(it.capture_id, it.task)
        if rid in seen:
            raise InputError(out, rid, "one labelled crop per capture and task", "two")
        seen.add(rid)
        if it.heatmap.shape != it.image.shape[:2]:
            raise InputError(it.source or None, f"{rid}.heatmap",
                             f"the image's size {it.image.shape[1]}×{it.image.shape[0]}",
                             f"{it.heatmap.shape[1]}×{it.heatmap.shape[0]}")
        sub = Path(it.task) / it.tool
        image, heat = (out / d / sub / f"{it.capture_id}.png" for d in ("egocentric", "GT"))
        write_image(image, it.image)
        write_heatmap(heat, it.heatmap)
        rows.append({"record_id": rid, "schema_version": SCHEMA_VERSION,
                     "capture_id": it.capture_id, "task": it.task, "tool": it.tool,
                     "status": "corrected", "operator": it.labelled_by,
                     "gesture_id": int(it.gesture_id), "capture_source": it.source,
                     "export_crop": list(it.crop) if it.crop else None,
                     "object_box": _source_box(it),
                     "export_image": str(image.relative_to(out)),
                     "export_heatmap": str(heat.relative_to(out)), "updated": utc_now()})
    table = pa.Table.from_pylist(rows) if rows else pa.table(
        {"record_id": pa.array([], pa.string()), "schema_version": pa.array([], pa.int64())})
    table = table.replace_schema_metadata({"gaafdex_schema_version": str(SCHEMA_VERSION)})
    parquet = atomic_write(out / "corrections.parquet", lambda tmp: pq.write_table(table, tmp))
    return {"parquet": parquet, "root": out, "rows": len(rows)}
