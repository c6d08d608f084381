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

The grasp a record holds, and what the model proposed, are :class:`~gaafdex_core.proposal.Grasp`
values with the same field names in the record, the Parquet columns (``proposed_`` before
the proposal's) and the proposal file.

A record made on one object of a capture (``object``: the candidate's id, or null for a box
an operator drew, and its box) is exported as the object's crop, the one the model saw
(:func:`~gaafdex_core.objects.crop_box`): the egocentric image, the GT heatmap and the COCO
keypoint in the crop's pixels (``export_crop`` names the crop in the capture's).

A record also carries the arm's flange target for its grasp (``arm``, recomputed from the
grasp on every save: :func:`~gaafdex_core.robot.arm.arm_target`, base = world) and, once the
grasp was executed on the hand, the outcome (``execution``:
:class:`~gaafdex_core.robot.fafm.GraspOutcome`, with the operator's success mark), so that
retraining can weight by real success; the export flattens both into columns.

Schema versions: 1 had no ``capture_path`` and kept a heatmap only when corrected; 2 called
the contact pixel ``fingertip_pixel``; 3 had no ``object``; 4 had no ``arm`` or
``execution``. Versions 1–4 are read (and written back as 5); other versions are refused by
name.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from gaafdex_core.capture.rgbd import check_capture_id
from gaafdex_core.errors import InputError
from gaafdex_core.hand import load_hand
from gaafdex_core.io import (
    atomic_write,
    read_json,
    write_heatmap,
    write_json,
)
from gaafdex_core.proposal import Grasp, check_confidence, check_object_ref
from gaafdex_core.robot.arm import arm_target, check_arm
from gaafdex_core.taxonomy import check_task, check_tool

SCHEMA_VERSION = 5
READABLE_VERSIONS = (1, 2, 3, 4, 5)
STATUSES = ("draft", "accepted", "corrected", "rejected", "skipped")
FINAL_STATUSES = ("accepted", "corrected", "rejected", "skipped")


class ConflictError(RuntimeError):
    """Someone else saved the record since it was read (a stale revision)."""


@dataclass
class CorrectionRecord:
    """One reviewed capture × task (DESIGN.md §4)."""

    record_id: str
    capture_id: str
    task: str
    tool: str | None
    status: str
    grasp: Grasp
    proposed: Grasp
    heatmap_path: str | None = None  # relative to the store (None: not saved, a draft)
    heatmap_source: str = "model"  # "model" (the proposal's heatmap) or "corrected"
    capture_path: str | None = None  # the capture folder the record was made from
    #: where the capture was recorded (a bag's frame: {"bag", "stamp_ns", "time_s", …})
    capture_origin: dict[str, Any] | None = None
    object: dict[str, Any] | None = None  # {"id": candidate id or None, "box": [u0, v0, u1, v1]}
    arm: dict[str, Any] | None = None  # the flange target of ``grasp`` (set on save)
    execution: dict[str, Any] | None = None  # the outcome on the hand (GraspOutcome's JSON)
    reject_reason: str | None = None
    model: str | None = None
    checkpoint: str | None = None
    proposal_source: str | None = None  # "model" (live) or "batch DIR" (precomputed)
    #: the proposal's confidence (:mod:`gaafdex_core.confidence`); None in older records
    confidence: dict[str, Any] | None = None
    operator: str = "operator"
    utc_time: str = ""
    seconds_spent: float = 0.0
    revision: int = 0
    schema_version: int = SCHEMA_VERSION

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        out = {k: v for k, v in asdict(self).items() if k not in ("grasp", "proposed")}
        return {**out, "grasp": self.grasp.to_json(), "proposed": self.proposed.to_json()}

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
        obj = _migrate(obj, version)
        for key in ("grasp", "proposed"):
            if key not in obj:
                raise InputError(source, key, "a grasp", "the field is missing")
        grasp = Grasp.from_json(obj["grasp"], source=source, field_name="grasp")
        proposed = Grasp.from_json(obj["proposed"], source=source, field_name="proposed")
        try:
            rest = {k: v for k, v in obj.items() if k not in ("grasp", "proposed")}
            rec = cls(grasp=grasp, proposed=proposed, **rest)
        except TypeError as err:
            raise InputError(source, None, "the correction-record fields", str(err)) from None
        _check_fields(rec, source)
        return rec


def _check_fields(rec: CorrectionRecord, source: str | None) -> None:
    """The rules a record is written by, checked when it is read (each error names the
    field): its id from a safe capture id and a task, known names, a heatmap path inside the
    store, numbers that are numbers."""
    check_capture_id(rec.capture_id, source=source)
    check_task(rec.task, source=source)
    if rec.tool is not None:
        check_tool(rec.tool, source=source)
    if rec.record_id != record_id(rec.capture_id, rec.task):
        raise InputError(source, "record_id", f"'{record_id(rec.capture_id, rec.task)}' (the "
                         "capture id and the task)", rec.record_id)
    if rec.status not in STATUSES:
        raise InputError(source, "status", f"one of {', '.join(STATUSES)}", rec.status)
    if rec.heatmap_source not in ("model", "corrected"):
        raise InputError(source, "heatmap_source", "model or corrected", rec.heatmap_source)
    if rec.heatmap_path is not None:
        p = PurePosixPath(str(rec.heatmap_path))
        if (not isinstance(rec.heatmap_path, str) or p.is_absolute() or ".." in p.parts
                or p.parts[:1] != ("heatmaps",) or p.suffix != ".png"):
            raise InputError(source, "heatmap_path", "a PNG under the store's heatmaps/",
                             rec.heatmap_path)
    if rec.object is not None:
        check_object_ref(rec.object, source, "object")
    if rec.arm is not None:
        check_arm(rec.arm, source, "arm")
    if rec.execution is not None:
        check_execution(rec.execution, source)
    if rec.confidence is not None:
        check_confidence(rec.confidence, source)
    if rec.capture_origin is not None and not isinstance(rec.capture_origin, dict):
        raise InputError(source, "capture_origin", "an object (where the frame was recorded)",
                         rec.capture_origin)
    for name in ("capture_path", "reject_reason", "model", "checkpoint", "proposal_source"):
        value = getattr(rec, name)
        if value is not None and not isinstance(value, str):
            raise InputError(source, name, "text or null", value)
    for name in ("operator", "utc_time"):
        if not isinstance(getattr(rec, name), str):
            raise InputError(source, name, "text", getattr(rec, name))
    for name, kind in (("revision", int), ("seconds_spent", (int, float))):
        value = getattr(rec, name)
        if isinstance(value, bool) or not isinstance(value, kind) or not (
                math.isfinite(value) and value >= 0):
            raise InputError(source, name, "a number ≥ 0", value)


def check_execution(value: Any, source: str | None) -> None:
    """A record's ``execution`` (GraspOutcome's JSON): the fields retraining reads."""
    if not isinstance(value, dict):
        raise InputError(source, "execution", "an object (an execution outcome)", value)
    if not isinstance(value.get("result"), str):
        raise InputError(source, "execution.result", "text (stable, timeout, fault, …)",
                         value.get("result"))
    if not isinstance(value.get("fingers"), dict):
        raise InputError(source, "execution.fingers", "an object by channel",
                         value.get("fingers"))
    if value.get("success") not in (None, True, False):
        raise InputError(source, "execution.success", "true, false or null",
                         value.get("success"))


def arm_of(grasp: Grasp) -> dict[str, Any]:
    """The flange target of a grasp (default mount, base = the capture's world)."""
    return arm_target(load_hand(), grasp.joints, grasp.functional_finger,
                      grasp.T_world_hand).to_json()


def _migrate(obj: dict[str, Any], version: int) -> dict[str, Any]:
    """A record of an older readable schema in the current one."""
    if version == SCHEMA_VERSION:
        return obj
    obj = dict(obj, schema_version=SCHEMA_VERSION)
    if version == 1:  # v1 kept a heatmap only when it was corrected
        obj["heatmap_source"] = "corrected" if obj.get("heatmap_path") else "model"
    for key in ("grasp", "proposed"):  # v1, v2: the contact pixel was "fingertip_pixel"
        if isinstance(obj.get(key), dict) and "fingertip_pixel" in obj[key]:
            g = dict(obj[key])
            g["contact_pixel"] = g.pop("fingertip_pixel")
            obj[key] = g
    return obj


def record_id(capture_id: str, task: str) -> str:
    """The record id (and file stem) of a capture × task."""
    return f"{capture_id}__{task}"


def utc_now() -> str:
    """The current UTC time, ISO 8601."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


class ReviewStore:
    """The records of one output folder, each written atomically with a revision check.

    A record file that cannot be read (truncated, another schema, a bad field) is never
    deleted: :meth:`set_aside` moves it to ``records/set_aside/`` with its reason beside it,
    and until then listings (:meth:`statuses`, :meth:`all`) pass over it and remember why in
    :attr:`unreadable`.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.records_dir = self.root / "records"
        self.set_aside_dir = self.records_dir / "set_aside"
        self.records_dir.mkdir(parents=True, exist_ok=True)
        self._lock_path = self.root / ".lock"
        self._status: dict[str, tuple[tuple[int, int], str | None]] = {}  # id → (file, status)
        self.unreadable: dict[str, str] = {}  # record id → why, as last seen

    def path(self, rid: str) -> Path:
        """The record file of a record id."""
        return self.records_dir / f"{rid}.json"

    def set_aside(self, rid: str, reason: str) -> Path | None:
        """Move an unreadable record file to ``records/set_aside/`` (never deleted), its
        reason in a ``.reason.txt`` beside it; returns where it went (None: it was gone)."""
        import fcntl

        with open(self._lock_path, "a+") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                src = self.path(rid)
                if not src.exists():
                    return None
                stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S%fZ")
                dst = self.set_aside_dir / f"{rid}.{stamp}.json"
                text = reason.strip() + "\n"
                self.set_aside_dir.mkdir(exist_ok=True)
                atomic_write(dst.with_suffix(".reason.txt"), lambda tmp: tmp.write_text(text))
                os.replace(src, dst)
                self.unreadable.pop(rid, None)
                self._status.pop(rid, None)
                return dst
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    def set_aside_unreadable(self) -> dict[str, str]:
        """Set aside every record that cannot be read; returns {record id: why}."""
        self.statuses()
        found = dict(self.unreadable)
        for rid, why in found.items():
            self.set_aside(rid, why)
        return found

    def load(self, rid: str) -> CorrectionRecord | None:
        """The saved record, or None."""
        p = self.path(rid)
        if not p.exists():
            return None
        rec = CorrectionRecord.from_json(read_json(p), source=str(p))
        if rec.record_id != rid:
            raise InputError(p, "record_id", f"'{rid}' (the file's name)", rec.record_id)
        return rec

    def status(self, rid: str) -> str | None:
        """A record's saved status (None without one, or when it cannot be read: see
        :attr:`unreadable`): a stat per call, the file read only when it changed."""
        try:
            return self._cached_status(rid, self.path(rid).stat())
        except FileNotFoundError:
            return None

    def statuses(self) -> dict[str, str]:
        """Every saved record's status, by record id, from one pass over the folder (only
        files changed since the last call are read), so a panel can show the progress of
        thousands of captures at each edit."""
        out = {}
        with os.scandir(self.records_dir) as it:
            for entry in it:
                if entry.name.endswith(".json") and not entry.name.startswith("."):
                    rid = entry.name[:-5]
                    try:
                        status = self._cached_status(rid, entry.stat())
                    except FileNotFoundError:  # replaced or removed meanwhile
                        status = self.status(rid)
                    if status is not None:
                        out[rid] = status
        return out

    def _cached_status(self, rid: str, st: os.stat_result) -> str | None:
        key = (st.st_ino, st.st_mtime_ns)  # each save renames a new file into place
        cached = self._status.get(rid)
        if cached is None or cached[0] != key:
            try:
                rec = self.load(rid)
                self.unreadable.pop(rid, None)
            except InputError as err:
                rec = None
                self.unreadable[rid] = str(err)
            cached = (key, rec.status if rec else None)
            self._status[rid] = cached
        return cached[1]

    def all(self) -> list[CorrectionRecord]:
        """Every saved record that can be read, by id (the others: :attr:`unreadable`)."""
        out = []
        for p in sorted(self.records_dir.glob("*.json")):
            try:
                rec = self.load(p.stem)
            except InputError as err:
                self.unreadable[p.stem] = str(err)
                continue
            if rec is not None:
                out.append(rec)
        return out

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
                record.arm = arm_of(record.grasp)
                # what is written must read back (a bad pose from a batch file, …): refused
                # here, naming the field, instead of a record the store then cannot read
                CorrectionRecord.from_json(json.loads(json.dumps(record.to_json())),
                                           source=str(self.path(record.record_id)))
                if heatmap is not None:
                    record.heatmap_path = self._save_heatmap(record, heatmap)
                write_json(self.path(record.record_id), record.to_json())
                return record
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    def _save_heatmap(self, record: CorrectionRecord, heatmap: np.ndarray) -> str:
        """Write a corrected heatmap as a PNG named by the record's revision (so the previous
        revision's file stays valid until the new record replaces it); returns its path
        relative to the store."""
        rel = Path("heatmaps") / record.task / (record.tool or "unknown") / \
            f"{record.capture_id}.r{record.revision}.png"
        write_heatmap(self.root / rel, heatmap)
        keep = {rel.name, f"{record.capture_id}.r{record.revision - 1}.png"}
        prefix = f"{record.capture_id}.r"
        for stale in (self.root / rel.parent).iterdir():
            revision = stale.name[len(prefix):].removesuffix(".png")
            if stale.name.startswith(prefix) and revision.isdigit() and stale.name not in keep:
                stale.unlink(missing_ok=True)  # older than the record now on disk names
        return str(rel)
