"""RGB-D captures: the :class:`RGBDCapture` value, the project's capture folder, and importers
of other formats (GraspNet, Open3D's RealSense recorder, TUM RGB-D, ``.npz``)."""

from gaafdex_core.capture.folder import (
    CAMERA_JSON,
    CaptureMeta,
    is_capture_folder,
    load_capture_folder,
    read_capture_meta,
    save_capture,
)
from gaafdex_core.capture.formats import CaptureFormat, detect_format, import_capture
from gaafdex_core.capture.rgbd import CameraIntrinsics, RGBDCapture, capture_info, check_pose

__all__ = [
    "CAMERA_JSON",
    "CameraIntrinsics",
    "CaptureFormat",
    "CaptureMeta",
    "RGBDCapture",
    "capture_info",
    "check_pose",
    "detect_format",
    "import_capture",
    "is_capture_folder",
    "load_capture_folder",
    "read_capture_meta",
    "save_capture",
]
