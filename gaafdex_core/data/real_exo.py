"""Real exocentric photos labelled by looking (``data/real/exocentric.json``): a person's hand
on a project tool, with the image-level label the weak branch learns from (task, tool) and
the box of the hand on the tool; written into an FAH-layout dataset's exocentric split, with
MediaPipe's landmarks beside each crop, for FuncExtract and ``gaafdex train``.

The file (schema 1)::

    {"schema_version": 1, "about": "…",
     "photos": [{"id": "doh_05_spray", "file": "real_adapt/hands_100doh_ihoi/docs_demo_05.jpg",
                 "source": "100doh", "size": [1280, 720], "provenance": "…",
                 "task": "press", "tool": "spraybottle", "box": [u0, v0, u1, v1],
                 "note": "…"}]}

``file`` is relative to the shared folder and never copied into the project; ``box``
(pixels, end exclusive) holds the hand and the tool: the crop the weak branch sees, as
AGD20K's exocentric images show the interaction. The pair must be one of FAH's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from gaafdex_core.data.real import (
    Box,
    RealFile,
    _box,
    _text,
    check_files,
    entry_head,
    read_entries,
)
from gaafdex_core.errors import InputError
from gaafdex_core.io import read_color, write_image, write_json
from gaafdex_core.taxonomy import check_task, check_tool, gesture_for

#: how far the crop reaches beyond the box, as a share of its longer side
CROP_MARGIN = 0.1
#: a smaller crop is scaled up to this shorter side (MediaPipe misses small hands; training
#: resizes every view to its own side anyway)
MIN_SIDE_PX = 448
#: the window MediaPipe looks for the hand in: the box grown by this share of its longer
#: side, that side scaled to DETECT_SIDE_PX (5 of the 7 photos' hands found, against 2 in
#: the crop itself)
DETECT_MARGIN = 0.5
DETECT_SIDE_PX = 640


@dataclass(frozen=True)
class RealExoPhoto(RealFile):
    """One labelled exocentric photo: its pair and the box of the hand on the tool."""

    task: str
    tool: str
    box: Box
    note: str = ""


def _photo(obj: Any, source: str, name: str) -> RealExoPhoto:
    rid, file, wh = entry_head(obj, ("id", "file", "source", "size", "task", "tool", "box",
                                     "provenance", "note"), source, name)
    task = check_task(_text(obj, "task", source, name), source=source, field=f"{name}.task")
    tool = check_tool(_text(obj, "tool", source, name), source=source, field=f"{name}.tool")
    if gesture_for(task, tool) is None:
        raise InputError(source, f"{name}.task", f"a task FAH pairs with {tool}", task)
    return RealExoPhoto(rid, file, _text(obj, "source", source, name), wh,
                        _text(obj, "provenance", source, name), task, tool,
                        _box(obj.get("box"), wh, source, f"{name}.box"),
                        _text(obj, "note", source, name, required=False))


def load_real_exocentric(path: str | Path, shared: str | Path | None = None
                         ) -> list[RealExoPhoto]:
    """The labelled photos of a file, every field checked (an :class:`InputError` naming the
    file and the field otherwise); with ``shared``, every image must exist there and be of
    its ``size``."""
    photos = read_entries(Path(path), "photos", "labelled photos", _photo)
    if shared is not None:
        check_files(Path(path), "photos", photos, shared)
    return photos


def crop_box(photo: RealExoPhoto) -> Box:
    """The crop the weak branch sees: the photo's box grown by :data:`CROP_MARGIN`."""
    return _window(photo, CROP_MARGIN)


def _window(photo: RealExoPhoto, margin: float) -> Box:
    """The photo's box grown by ``margin`` × its longer side, inside the image."""
    u0, v0, u1, v1 = photo.box
    m = round(margin * max(u1 - u0, v1 - v0))
    w, h = photo.size
    return max(0, u0 - m), max(0, v0 - m), min(w, u1 + m), min(h, v1 + m)


def _resized(rgb: np.ndarray, scale: float) -> np.ndarray:
    return cv2.resize(rgb, (round(rgb.shape[1] * scale), round(rgb.shape[0] * scale)),
                      interpolation=cv2.INTER_CUBIC if scale > 1 else cv2.INTER_AREA)


def write_exocentric(photos: Sequence[RealExoPhoto], shared: str | Path, root: str | Path,
                     *, landmarks: bool = True) -> tuple[int, int]:
    """Each photo's crop (:func:`crop_box`, scaled up to :data:`MIN_SIDE_PX` when smaller) as
    ``<root>/Seen/trainset/exocentric/<task>/<tool>/<tool>_real_<id>.jpg`` and, with
    ``landmarks``, MediaPipe's main hand beside it in the crop's pixels. The hand is looked
    for in a wider window (:data:`DETECT_MARGIN`, its longer side scaled to
    :data:`DETECT_SIDE_PX`): MediaPipe's palm detector misses a hand cut off at the wrist.
    Returns (photos written, crops with a hand)."""
    from gaafdex_core.data.fah import EXO_DIR

    detector = None
    if landmarks:
        from gaafdex_core.landmarks import DetectedHand, HandDetector, landmarks_record

        detector = HandDetector()
    found = 0
    try:
        for ph in photos:
            image = read_color(ph.path(shared))
            u0, v0, u1, v1 = crop_box(ph)
            scale = max(1.0, MIN_SIDE_PX / min(u1 - u0, v1 - v0))
            crop = image[v0:v1, u0:u1]
            stem = Path(root) / EXO_DIR / ph.task / ph.tool / f"{ph.tool}_real_{ph.id}"
            write_image(stem.with_name(f"{stem.name}.jpg"),
                        _resized(crop, scale) if scale > 1 else crop)
            if detector is None:
                continue
            a0, b0, a1, b1 = _window(ph, DETECT_MARGIN)
            s = DETECT_SIDE_PX / max(a1 - a0, b1 - b0)
            hands = [DetectedHand((h.landmarks_px / s + (a0 - u0, b0 - v0)) * scale,
                                  h.handedness, h.score)
                     for h in detector(np.ascontiguousarray(_resized(image[b0:b1, a0:a1], s)))]
            size = (round((u1 - u0) * scale), round((v1 - v0) * scale))
            record = landmarks_record(hands, size)
            found += record["landmarks_px"] is not None
            write_json(stem.with_name(f"{stem.name}.landmarks.json"), record)
    finally:
        if detector is not None:
            detector.close()
    return len(photos), found
