"""Exported corrections as training data: the Parquet file of a review export and the images
and heatmaps beside it, one sample per accepted or corrected record.

Rejected and skipped records are left out (with a count). A held-out part for evaluation is
chosen deterministically: within each task × tool, records sorted by capture id, every
``holdout_every``-th one (the last of each group of that size).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gaafdex_core.errors import InputError
from gaafdex_core.io import read_color, read_heatmap
from gaafdex_core.records import SCHEMA_VERSION
from gaafdex_core.taxonomy import check_task

USED_STATUSES = ("accepted", "corrected")
#: Every N-th record per task × tool is held out for evaluation (see :meth:`CorrectionSet.split`).
DEFAULT_HOLDOUT_EVERY = 3


@dataclass(frozen=True)
class CorrectionSample:
    """One accepted or corrected record: what the model should have said for an image."""

    record_id: str
    capture_id: str
    task: str
    tool: str | None
    status: str
    gesture_id: int
    image_path: Path
    heatmap_path: Path


def export_parquet(review_dir: str | Path) -> Path:
    """The Parquet file of a review folder (``<dir>/export/``) or of an export folder."""
    d = Path(review_dir)
    for p in (d / "export" / "corrections.parquet", d / "corrections.parquet", d):
        if p.is_file():
            return p
    raise InputError(d, "corrections.parquet", "a review folder with an export (press Export "
                     "in the app) or the export folder itself", "no corrections.parquet")


def read_export_rows(review_dir: str | Path) -> tuple[Path, list[dict]]:
    """The export's rows, refusing another schema version by name."""
    import pyarrow.parquet as pq

    path = export_parquet(review_dir)
    try:
        table = pq.read_table(path)
    except Exception as err:  # pyarrow raises several types for a broken file
        raise InputError(path, None, "a Parquet file", f"{type(err).__name__}: {err}") from None
    if table.num_rows and "schema_version" not in table.column_names:
        raise InputError(path, "schema_version", "a gaafdex corrections export", "no such column")
    rows = table.to_pylist()
    for row in rows:  # 5 only added the arm and execution columns: 4 reads the same
        if row.get("schema_version") not in (4, SCHEMA_VERSION):
            raise InputError(path, "schema_version",
                             f"an export of schema version 4 or {SCHEMA_VERSION}; re-export "
                             "the review folder with this gaafdex (it reads older records)",
                             row.get("schema_version"))
    return path, rows


@dataclass
class CorrectionSet:
    """The usable samples of an export and how many records were left out, by status."""

    root: Path
    samples: list[CorrectionSample]
    left_out: dict[str, int] = field(default_factory=dict)

    @classmethod
    def load(cls, review_dir: str | Path, *, quiet: bool = False) -> CorrectionSet:
        path, rows = read_export_rows(review_dir)
        root = path.parent
        samples: list[CorrectionSample] = []
        left_out: dict[str, int] = {}
        for row in rows:
            status = str(row.get("status"))
            if status not in USED_STATUSES:
                left_out[status] = left_out.get(status, 0) + 1
                continue
            rid = str(row.get("record_id"))
            check_task(str(row.get("task")), source=str(path))
            for key in ("export_image", "export_heatmap"):
                if not row.get(key) or not (root / row[key]).is_file():
                    raise InputError(path, f"{rid}.{key}", "a file exported beside the Parquet",
                                     row.get(key))
            samples.append(CorrectionSample(
                rid, row["capture_id"], row["task"], row.get("tool"), status,
                int(row["gesture_id"]), root / row["export_image"], root / row["export_heatmap"]))
        out = cls(root, samples, left_out)
        if not quiet:
            gone = ", ".join(f"{n} {s}" for s, n in sorted(left_out.items())) or "none"
            print(f"corrections: {len(samples)} records used from {path} (left out: {gone})")
        return out

    def __len__(self) -> int:
        return len(self.samples)

    def image(self, i: int) -> np.ndarray:
        """The egocentric image (H×W×3 uint8 RGB)."""
        return read_color(self.samples[i].image_path)

    def heatmap(self, i: int) -> np.ndarray:
        """The corrected (or accepted) heatmap, H×W in [0, 1]."""
        return read_heatmap(self.samples[i].heatmap_path)

    def split(self, holdout_every: int = DEFAULT_HOLDOUT_EVERY
              ) -> tuple[CorrectionSet, CorrectionSet]:
        """(train, held-out): per task × tool, every ``holdout_every``-th record by capture
        id is held out; ``holdout_every`` 0 holds nothing out."""
        train: list[CorrectionSample] = []
        held: list[CorrectionSample] = []
        groups: dict[tuple[str, str | None], list[CorrectionSample]] = {}
        for s in self.samples:
            groups.setdefault((s.task, s.tool), []).append(s)
        for key in sorted(groups, key=str):
            for j, s in enumerate(sorted(groups[key], key=lambda x: x.capture_id)):
                is_held = holdout_every > 0 and j % holdout_every == holdout_every - 1
                (held if is_held else train).append(s)
        return (CorrectionSet(self.root, train, self.left_out),
                CorrectionSet(self.root, held, self.left_out))
