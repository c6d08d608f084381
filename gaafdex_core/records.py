"""Correction records: one per reviewed capture × task, saved atomically as JSON while the
operator works, with a revision number so two operators never silently overwrite each other;
exported to Parquet, AGD20K-layout heatmaps and COCO-keypoint JSON for training.

Folder layout of a review store::

    <out>/records/<capture_id>__<task>.json     the records (schema below)
    <out>/heatmaps/<task>/<tool>/<capture_id>.r<revision>.png  corrected heatmaps (0–255)
    <out>/export/corrections.parquet            what Export writes (one row per final record)
    <out>/export/egocentric/<task>/<tool>/<capture_id>.png   the capture's image
    <out>/export/GT/<task>/<tool>/<capture_id>.png           the record's heatmap (0–255)
    <out>/export/keypoints_coco.json

Schema versions: 1 had no ``capture_path`` and kept a heatmap only when corrected; version-1
records are read (and written back as version 2); other versions are refused by name.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.capture import atomic_write_bytes
from gaafdex_core.errors import InputError

SCHEMA_VERSION = 2
READABLE_VERSIONS = (1, 2)
STATUSES = ("draft", "accepted", "corrected", "rejected", "skipped")
FINAL_STATUSES = ("accepted", "corrected", "rejected", "skipped")


class ConflictError(RuntimeError):
    """Someone else saved the record since it was read (a stale revision)."""


@dataclass
class GraspFields:
    """The grasp a record holds (what the model proposed, or the operator's correction)."""

    fingertip_pixel: list[int]
    contact_camera: list[float]
    contact_world: list[float]
    functional_finger: str
    gesture_id: int
    joints: dict[str, float]
    T_world_hand: list[list[float]]


@dataclass
class CorrectionRecord:
    """One reviewed capture × task (DESIGN.md §4)."""

    record_id: str
    capture_id: str
    task: str
    tool: str | None
    status: str
    grasp: GraspFields
    proposed: GraspFields
    heatmap_path: str | None = None  # relative to the store (None: not saved, a draft)
    heatmap_source: str = "model"  # "model" (the proposal's heatmap) or "corrected"
    capture_path: str | None = None  # the capture folder the record was made from
    reject_reason: str | None = None
    model: str | None = None
    checkpoint: str | None = None
    operator: str = "operator"
    utc_time: str = ""
    seconds_spent: float = 0.0
    revision: int = 0
    schema_version: int = SCHEMA_VERSION

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return asdict(self)

    @classmethod
    def from_json(cls, obj: Any, *, source: str | None = None) -> CorrectionRecord:
        """Read a record, refusing other schema versions with a message naming the version."""
        if not isinstance(obj, dict):
            raise InputError(source, None, "a JSON object", type(obj).__name__)
        version = obj.get("schema_version")
        if version not in READABLE_VERSIONS:
            readable = " or ".join(map(str, READABLE_VERSIONS))
            raise InputError(source, "schema_version", f"a record of schema version {readable}"
                             f" (this gaafdex writes {SCHEMA_VERSION})", version)
        if version == 1:  # migrate: v1 kept a heatmap only when it was corrected
            obj = dict(obj, schema_version=SCHEMA_VERSION,
                       heatmap_source="corrected" if obj.get("heatmap_path") else "model")
        try:
            grasp = GraspFields(**obj["grasp"])
            proposed = GraspFields(**obj["proposed"])
            rest = {k: v for k, v in obj.items() if k not in ("grasp", "proposed")}
            rec = cls(grasp=grasp, proposed=proposed, **rest)
        except (KeyError, TypeError) as err:
            raise InputError(source, None, "the correction-record fields", str(err)) from None
        if rec.status not in STATUSES:
            raise InputError(source, "status", f"one of {', '.join(STATUSES)}", rec.status)
        return rec


def record_id(capture_id: str, task: str) -> str:
    """The record id (and file stem) of a capture × task."""
    return f"{capture_id}__{task}"


def utc_now() -> str:
    """The current UTC time, ISO 8601."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


class ReviewStore:
    """The records of one output folder, each written atomically with a revision check."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.records_dir = self.root / "records"
        self.records_dir.mkdir(parents=True, exist_ok=True)
        self._lock_path = self.root / ".lock"
        self._status: dict[str, tuple[tuple[int, int], str | None]] = {}  # id → (file, status)

    def path(self, rid: str) -> Path:
        return self.records_dir / f"{rid}.json"

    def load(self, rid: str) -> CorrectionRecord | None:
        """The saved record, or None."""
        p = self.path(rid)
        if not p.exists():
            return None
        try:
            obj = json.loads(p.read_text())
        except json.JSONDecodeError as err:
            raise InputError(p, None, "a correction record (JSON)", str(err)) from None
        return CorrectionRecord.from_json(obj, source=str(p))

    def status(self, rid: str) -> str | None:
        """A record's saved status (None without one): a stat per call, the file read only
        when it changed, so panels can show every record's status at each edit."""
        try:
            st = self.path(rid).stat()
        except FileNotFoundError:
            return None
        key = (st.st_ino, st.st_mtime_ns)  # each save renames a new file into place
        cached = self._status.get(rid)
        if cached is None or cached[0] != key:
            rec = self.load(rid)
            cached = (key, rec.status if rec else None)
            self._status[rid] = cached
        return cached[1]

    def all(self) -> list[CorrectionRecord]:
        """Every saved record, by id."""
        return [r for r in (self.load(p.stem) for p in sorted(self.records_dir.glob("*.json")))
                if r is not None]

    def save(self, record: CorrectionRecord, *, expected_revision: int,
             heatmap: np.ndarray | None = None) -> CorrectionRecord:
        """Write ``record`` as revision ``expected_revision + 1`` (and its corrected
        ``heatmap``, H×W in [0, 1], as an AGD20K PNG whose path goes into the record).

        Raises :class:`ConflictError` when the saved record's revision is not
        ``expected_revision`` (someone else saved it meanwhile); nothing is written then.
        Each file is replaced atomically, the heatmap before the record that names it, so a
        crash at any point leaves the previous record readable and complete.
        """
        import fcntl

        with open(self._lock_path, "a+") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                current = self.load(record.record_id)
                have = current.revision if current else 0
                if have != expected_revision:
                    who = current.operator if current else "?"
                    raise ConflictError(f"{record.record_id} was saved by {who} (revision "
                                        f"{have}) after you opened it (revision "
                                        f"{expected_revision}); reload it to see their change")
                record.revision = expected_revision + 1
                record.utc_time = utc_now()
                if heatmap is not None:
                    record.heatmap_path = self._save_heatmap(record, heatmap)
                atomic_write_bytes(self.path(record.record_id),
                              (json.dumps(record.to_json(), indent=2) + "\n").encode())
                return record
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    def _save_heatmap(self, record: CorrectionRecord, heatmap: np.ndarray) -> str:
        """Write a corrected heatmap as a PNG named by the record's revision (so the previous
        revision's file stays valid until the new record replaces it); returns its path
        relative to the store."""
        import cv2

        rel = Path("heatmaps") / record.task / (record.tool or "unknown") / \
            f"{record.capture_id}.r{record.revision}.png"
        ok, buf = cv2.imencode(".png", np.round(np.clip(heatmap, 0, 1) * 255).astype(np.uint8))
        assert ok, "PNG encoding failed"
        atomic_write_bytes(self.root / rel, buf.tobytes())
        keep = {rel.name, f"{record.capture_id}.r{record.revision - 1}.png"}
        for stale in (self.root / rel.parent).glob(f"{record.capture_id}.r*.png"):
            if stale.name not in keep:  # older than the record now on disk names
                stale.unlink(missing_ok=True)
        return str(rel)


# ---------------------------------------------------------------------------- export


COCO_KEYPOINTS = ["functional_fingertip", "contact"]


def _capture_color(rec: CorrectionRecord) -> Path | None:
    """The colour image of the record's capture folder, when it is still there."""
    if not rec.capture_path:
        return None
    for name in ("color.png", "color.jpg"):
        p = Path(rec.capture_path) / name
        if p.exists():
            return p
    return None


def export(store: ReviewStore, *, out: Path | None = None) -> dict[str, Path]:
    """Write the final records as Parquet (one row per record, flat columns), their
    heatmaps in the AGD20K layout, and COCO-keypoint JSON; returns the paths."""
    import shutil

    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out) if out else store.root / "export"
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    coco_images, coco_annotations = [], []
    for i, rec in enumerate(r for r in store.all() if r.status in FINAL_STATUSES):
        row = {k: v for k, v in rec.to_json().items() if k not in ("grasp", "proposed")}
        for prefix, g in (("", rec.grasp), ("proposed_", rec.proposed)):
            row[f"{prefix}fingertip_u"], row[f"{prefix}fingertip_v"] = g.fingertip_pixel
            row[f"{prefix}contact_camera"] = g.contact_camera
            row[f"{prefix}contact_world"] = g.contact_world
            row[f"{prefix}functional_finger"] = g.functional_finger
            row[f"{prefix}gesture_id"] = g.gesture_id
            row[f"{prefix}joints_json"] = json.dumps(g.joints)
            row[f"{prefix}T_world_hand"] = [x for r in g.T_world_hand for x in r]
        sub = Path(rec.task) / (rec.tool or "unknown")
        row["export_heatmap"] = row["export_image"] = None
        if rec.heatmap_path:
            dst = out / "GT" / sub / f"{rec.capture_id}.png"
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(store.root / rec.heatmap_path, dst)
            row["export_heatmap"] = str(dst.relative_to(out))
        color = _capture_color(rec)
        if color is not None:
            dst = out / "egocentric" / sub / f"{rec.capture_id}{color.suffix}"
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(color, dst)
            row["export_image"] = str(dst.relative_to(out))
        rows.append(row)
        coco_images.append({"id": i, "file_name": f"{rec.capture_id}/color.png",
                            "capture_id": rec.capture_id})
        u, v = rec.grasp.fingertip_pixel
        coco_annotations.append({"id": i, "image_id": i, "category_id": 1,
                                 "keypoints": [u, v, 2, u, v, 2], "num_keypoints": 2,
                                 "task": rec.task, "status": rec.status,
                                 "gesture_id": rec.grasp.gesture_id})
    table = (pa.Table.from_pylist(rows) if rows
             else pa.table({"record_id": pa.array([], pa.string()),
                            "schema_version": pa.array([], pa.int64())}))
    table = table.replace_schema_metadata({"gaafdex_schema_version": str(SCHEMA_VERSION)})
    parquet = out / "corrections.parquet"
    tmp = parquet.with_suffix(".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, parquet)
    coco = {"info": {"description": "GAAF-Dex corrected grasps", "date_created": utc_now()},
            "images": coco_images, "annotations": coco_annotations,
            "categories": [{"id": 1, "name": "hand", "keypoints": COCO_KEYPOINTS,
                            "skeleton": [[1, 2]]}]}
    coco_path = out / "keypoints_coco.json"
    atomic_write_bytes(coco_path, (json.dumps(coco, indent=2) + "\n").encode())
    return {"parquet": parquet, "coco": coco_path, "root": out}

