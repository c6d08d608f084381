"""Hand landmarks for exocentric images with MediaPipe Hands (the ``[hands]`` extra).

MediaPipe 0.10.14 ships its hand models inside its wheel and runs offline on the CPU. It is
installed with ``--no-deps`` (its own pins clash with opencv-python-headless); setup.sh does
that. Results are written beside each image as ``<stem>.landmarks.json`` (21 points,
MediaPipe order, pixels), so training never needs MediaPipe.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.errors import InputError
from gaafdex_core.io import read_color, write_json

MEDIAPIPE_VERSION = "0.10.14"


@dataclass(frozen=True)
class DetectedHand:
    """One hand: 21×2 pixel landmarks, handedness label and its score."""

    landmarks_px: np.ndarray
    handedness: str
    score: float

    @property
    def area(self) -> float:
        """Area of the landmarks' bounding box (pixels²)."""
        span = self.landmarks_px.max(axis=0) - self.landmarks_px.min(axis=0)
        return float(span[0] * span[1])


class HandDetector:
    """MediaPipe Hands in static-image mode (up to ``max_hands`` hands per image)."""

    def __init__(self, max_hands: int = 2, min_confidence: float = 0.5) -> None:
        try:
            from mediapipe.python.solutions import hands
        except ImportError as err:
            raise InputError(None, "mediapipe", f"mediapipe=={MEDIAPIPE_VERSION} installed "
                             "(pip install --no-deps mediapipe==0.10.14 absl-py attrs "
                             "flatbuffers matplotlib, or scripts/setup.sh)", str(err)) from None
        self._hands = hands.Hands(static_image_mode=True, max_num_hands=max_hands,
                                  min_detection_confidence=min_confidence)

    def __call__(self, rgb: np.ndarray) -> list[DetectedHand]:
        """Every hand found in an H×W×3 uint8 RGB image."""
        h, w = rgb.shape[:2]
        result = self._hands.process(np.ascontiguousarray(rgb))
        out = []
        for lms, hand in zip(result.multi_hand_landmarks or [],
                             result.multi_handedness or [], strict=False):
            pts = np.array([[p.x * w, p.y * h] for p in lms.landmark])
            cls = hand.classification[0]
            out.append(DetectedHand(pts, cls.label, float(cls.score)))
        return out

    def close(self) -> None:
        """Free MediaPipe's graph."""
        self._hands.close()


def landmarks_record(hands: list[DetectedHand], image_size: tuple[int, int]) -> dict[str, Any]:
    """The ``<stem>.landmarks.json`` content for an image of ``image_size`` (w, h): the main
    (largest) hand's landmarks, or ``landmarks_px`` None when no hand was found."""
    record: dict[str, Any] = {
        "format": "mediapipe_hand_21", "source": f"mediapipe {MEDIAPIPE_VERSION}",
        "image_size": list(image_size), "landmarks_px": None, "hands": len(hands)}
    if hands:
        main = max(hands, key=lambda hd: hd.area)
        record.update(landmarks_px=np.round(main.landmarks_px, 2).tolist(),
                      handedness=main.handedness, score=round(main.score, 4))
    return record


def write_dataset_landmarks(root: Path, *, overwrite: bool = False) -> tuple[int, int]:
    """Detect the main (largest) hand in every exocentric image of an FAH-layout dataset and
    write ``<stem>.landmarks.json`` beside it. Returns (images, images with a hand)."""
    from gaafdex_core.data.fah import EXO_DIR, IMAGE_SUFFIXES

    base = Path(root) / EXO_DIR
    if not base.is_dir():
        raise InputError(root, EXO_DIR, "an FAH-layout dataset with exocentric images",
                         "no such folder")
    images = sorted(p for p in base.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
    detector = HandDetector()
    found = 0
    try:
        for img in images:
            target = img.with_name(f"{img.stem}.landmarks.json")
            if target.exists() and not overwrite:
                found += 1
                continue
            rgb = read_color(img)
            record = landmarks_record(detector(rgb), (rgb.shape[1], rgb.shape[0]))
            found += record["landmarks_px"] is not None
            write_json(target, record)
    finally:
        detector.close()
    return len(images), found
