"""FAH / AGD20K-layout datasets: the training images (exocentric with hand landmarks,
egocentric) and the test images with their GT heatmaps (DESIGN.md §4)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaafdex_core.errors import InputError
from gaafdex_core.io import read_heatmap
from gaafdex_core.taxonomy import TASKS, TOOLS, gesture_for

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
EXO_DIR = "Seen/trainset/exocentric"
EGO_DIR = "Seen/trainset/egocentric"
TEST_DIR = "Seen/testset/egocentric"
GT_DIR = "Seen/testset/GT"


@dataclass(frozen=True)
class FAHImage:
    """One image of the dataset, with its labels."""

    path: Path
    task: str
    tool: str
    gt_path: Path | None = None
    landmarks_path: Path | None = None

    @property
    def gesture(self) -> int:
        """The published gesture id of the image's task–tool pair (−1 when FAH has none)."""
        gid = gesture_for(self.task, self.tool)
        return -1 if gid is None else gid


def read_gt(image: FAHImage) -> np.ndarray:
    """A test image's GT heatmap (AGD20K: 0–255 grayscale) as H×W float32 in [0, 1]."""
    if image.gt_path is None:
        raise InputError(image.path, "GT", "a test image with a GT heatmap", "none")
    gt = read_heatmap(image.gt_path)
    if not gt.max() > 0:  # KLD/SIM/NSS of an empty GT are 0/0: it would score as a zero
        raise InputError(image.gt_path, "GT", "a GT heatmap with some positive heat",
                         "an all-zero heatmap")
    return gt


def read_landmarks(path: Path | None) -> np.ndarray | None:
    """21×2 pixel landmarks from a ``<stem>.landmarks.json`` (None if there is no file)."""
    if path is None or not path.exists():
        return None
    try:
        rec = json.loads(path.read_text())
        if rec.get("landmarks_px") is None:  # MediaPipe found no hand
            return None
        lm = np.asarray(rec["landmarks_px"], dtype=np.float64)
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        raise InputError(path, "landmarks_px", "21 [u, v] pixel pairs", str(err)) from None
    if lm.shape != (21, 2):
        raise InputError(path, "landmarks_px", "21 [u, v] pixel pairs", f"shape {lm.shape}")
    return lm


def _scan(root: Path, sub: str, *, with_gt: bool = False,
          with_landmarks: bool = False) -> list[FAHImage]:
    base = root / sub
    out: list[FAHImage] = []
    if not base.is_dir():
        return out
    for task_dir in sorted(p for p in base.iterdir() if p.is_dir()):
        if task_dir.name not in TASKS:
            raise InputError(task_dir, "task folder", f"one of {', '.join(TASKS)}",
                             task_dir.name)
        for tool_dir in sorted(p for p in task_dir.iterdir() if p.is_dir()):
            if tool_dir.name not in TOOLS:
                raise InputError(tool_dir, "tool folder", "an FAH tool name", tool_dir.name)
            for img in sorted(p for p in tool_dir.iterdir()
                              if p.suffix.lower() in IMAGE_SUFFIXES):
                gt = None
                if with_gt:
                    gt = root / GT_DIR / task_dir.name / tool_dir.name / f"{img.stem}.png"
                    if not gt.exists():
                        continue
                lm = tool_dir / f"{img.stem}.landmarks.json" if with_landmarks else None
                out.append(FAHImage(img, task_dir.name, tool_dir.name, gt, lm))
    return out


@dataclass
class FAHDataset:
    """The three parts of an FAH-layout folder."""

    root: Path
    exo: list[FAHImage]
    ego: list[FAHImage]
    test: list[FAHImage]

    @classmethod
    def load(cls, root: str | Path, *, need_train: bool = True) -> FAHDataset:
        """Scan ``root``; a dataset without training images (or test images) is refused."""
        root = Path(root)
        if not root.is_dir():
            raise InputError(root, None, "an FAH/AGD20K-layout dataset folder", "no such folder")
        ds = cls(root, _scan(root, EXO_DIR, with_landmarks=True), _scan(root, EGO_DIR),
                 _scan(root, TEST_DIR, with_gt=True))
        if need_train and (not ds.exo or not ds.ego):
            raise InputError(root, f"{EXO_DIR} and {EGO_DIR}",
                             "exocentric and egocentric training images",
                             f"{len(ds.exo)} exocentric, {len(ds.ego)} egocentric")
        if not ds.test:
            raise InputError(root, f"{TEST_DIR} + {GT_DIR}",
                             "test images with GT heatmaps", "none")
        return ds
