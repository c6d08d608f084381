"""GAAF-Dex: functional-finger affordances and Inspire-hand grasps from RGB-D captures.

The public API: captures (:class:`RGBDCapture`, :func:`load_capture_folder`,
:func:`import_capture`, :func:`save_capture`), the hand (:func:`load_hand`,
:func:`get_gesture`), post-processing (:class:`Grasp`, :func:`propose_grasp`,
:func:`grasp_at_pixel`), the model (:class:`Predictor`, loaded on first use: it brings torch),
correction records and their export (:class:`ReviewStore`, :class:`CorrectionRecord`,
:func:`export`), and the one error type for bad input, :class:`InputError`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from gaafdex_core.capture import (
    RGBDCapture,
    capture_info,
    import_capture,
    load_capture_folder,
    save_capture,
)
from gaafdex_core.errors import InputError
from gaafdex_core.export import export
from gaafdex_core.grasp import grasp_at_pixel, propose_grasp
from gaafdex_core.hand import InspireHand, get_gesture, load_hand
from gaafdex_core.proposal import Grasp, GraspProposal
from gaafdex_core.records import CorrectionRecord, ReviewStore

if TYPE_CHECKING:
    from gaafdex_core.predict import Predictor

__version__ = "0.1.0"
__all__ = [
    "CorrectionRecord",
    "Grasp",
    "GraspProposal",
    "InputError",
    "InspireHand",
    "Predictor",
    "RGBDCapture",
    "ReviewStore",
    "__version__",
    "capture_info",
    "export",
    "get_gesture",
    "grasp_at_pixel",
    "import_capture",
    "load_capture_folder",
    "load_hand",
    "propose_grasp",
    "save_capture",
]


def __getattr__(name: str) -> Any:
    if name == "Predictor":  # torch is imported only by those who use the model
        from gaafdex_core.predict import Predictor

        return Predictor
    raise AttributeError(f"module 'gaafdex_core' has no attribute {name!r}")
