"""The target a prediction runs on: the whole image, an object candidate, or a user's box."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.errors import InputError
from gaafdex_core.objects.scene import ObjectCandidate


@dataclass(frozen=True)
class Target:
    """What the model is run on: the whole image (``box`` None), or an object's ``box``
    (u0, v0, u1, v1, end exclusive) and ``mask`` (H×W bool; the box when there is no mask),
    with the candidate's ``object_id`` when it is one."""

    box: tuple[int, int, int, int] | None = None
    mask: np.ndarray | None = None
    object_id: int | None = None

    @classmethod
    def of(cls, obj: ObjectCandidate) -> Target:
        """The target of an object candidate."""
        return cls(obj.box, obj.mask, obj.id)

    @classmethod
    def from_box(cls, box: Any, capture: RGBDCapture, *, source: str | None = "--box"
                 ) -> Target:
        """A target from a user's box, checked against the image."""
        try:
            u0, v0, u1, v1 = (int(x) for x in box)
        except (TypeError, ValueError):
            raise InputError(None, source, "four integers U0 V0 U1 V1", box) from None
        if not (0 <= u0 < u1 <= capture.width and 0 <= v0 < v1 <= capture.height):
            raise InputError(None, source, f"0 ≤ U0 < U1 ≤ {capture.width} and 0 ≤ V0 < V1 ≤ "
                             f"{capture.height} (pixels, end exclusive)", [u0, v0, u1, v1])
        mask = np.zeros((capture.height, capture.width), dtype=bool)
        mask[v0:v1, u0:u1] = True
        return cls((u0, v0, u1, v1), mask)

    def to_json(self) -> dict[str, Any] | None:
        """The proposal's ``object`` field (None for the whole image)."""
        if self.box is None:
            return None
        return {"id": self.object_id, "box": [int(x) for x in self.box]}
