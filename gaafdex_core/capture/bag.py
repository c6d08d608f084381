"""Recordings as a source of RGB-D frames: which paths are bags (ROS 1 bags, ROS 2 bags in
sqlite3 and MCAP, RealSense Viewer ``.bag`` files: ROS 1 bags with RealSense's topic names),
their topics, and the ones an import reads; opened with ``rosbags``.

Topics are found by type (``sensor_msgs/Image``, ``CompressedImage``, ``CameraInfo``,
``tf2_msgs/TFMessage``) and name (depth topics say "depth"; infrared streams are not
colour); each image topic's camera info is the ``CameraInfo`` topic sharing its longest
namespace. When more than one colour or depth topic is found, the error lists every topic
with its type and count, and ``--color-topic`` / ``--depth-topic`` pick.

Reading the frames (two passes, streamed): :mod:`gaafdex_core.capture.bag_import`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gaafdex_core.errors import InputError

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
TF_TYPE = "tf2_msgs/msg/TFMessage"


def is_bag(path: Path) -> bool:
    """A ROS 1 / RealSense ``.bag`` file or a ROS 2 bag folder (``metadata.yaml``)."""
    path = Path(path)
    return (path.is_file() and path.suffix == ".bag") or (
        path.is_dir() and (path / "metadata.yaml").exists())


@dataclass
class Topic:
    """One topic of a bag: its type and message count."""

    name: str
    msgtype: str
    count: int


@dataclass
class BagTopics:
    """The topics an import reads."""

    color: str
    depth: str
    color_info: str
    depth_info: str | None
    depth_units: str | None = None  # RealSense: the depth sensor's "Depth Units" option
    extrinsics: dict[str, str] = field(default_factory=dict)  # RealSense: stream → tf topic


def _open(path: Path) -> Any:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if not Path(path).exists():
        raise InputError(path, None, "an existing bag file or ROS 2 bag folder", "no such path")
    reader = AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
    try:
        reader.open()
    except Exception as err:  # rosbags raises its own error types for each format
        raise InputError(path, None, "a readable ROS 1 / ROS 2 bag",
                         f"{type(err).__name__}: {err}") from None
    return reader


def _topics(reader: Any) -> list[Topic]:
    out = []
    for name, info in sorted(reader.topics.items()):
        out.append(Topic(name, info.msgtype or "?", int(info.msgcount)))
    return out


def _listing(topics: Sequence[Topic]) -> str:
    return "; ".join(f"{t.name} ({t.msgtype}, {t.count})" for t in topics)


def _segments(topic: str) -> list[str]:
    return [s for s in topic.split("/") if s]


def _info_for(image: str, infos: Sequence[str]) -> str | None:
    """The CameraInfo topic that shares the longest namespace with ``image``."""
    def shared(info: str) -> int:
        n = 0
        for a, b in zip(_segments(image), _segments(info), strict=False):
            if a != b:
                break
            n += 1
        return n
    scored = sorted(((shared(i), i) for i in infos), reverse=True)
    if not scored or scored[0][0] == 0 or (len(scored) > 1 and scored[1][0] == scored[0][0]):
        return None
    return scored[0][1]


def choose_topics(path: Path, topics: Sequence[Topic], *, color: str | None = None,
                  depth: str | None = None, info: str | None = None) -> BagTopics:
    """The colour, depth and camera-info topics (auto-detected where unambiguous)."""
    by_name = {t.name: t for t in topics}
    images = [t for t in topics if t.msgtype in IMAGE_TYPES and t.count]
    depths = [t for t in images if "depth" in t.name.lower()]
    colors = [t for t in images if t not in depths and not any(
        k in t.name.lower() for k in ("infra", "ir/", "confidence"))]
    infos = [t.name for t in topics if t.msgtype == INFO_TYPE]
    for flag, given, kind in (("--color-topic", color, "image"),
                              ("--depth-topic", depth, "image"), ("--info-topic", info, "info")):
        if given is not None:
            want = IMAGE_TYPES if kind == "image" else (INFO_TYPE,)
            if given not in by_name or by_name[given].msgtype not in want:
                raise InputError(path, flag, f"a {' or '.join(want)} topic of the bag "
                                 f"({_listing([t for t in topics if t.msgtype in want])})",
                                 given)
    if depth is None:
        if not depths:
            raise InputError(path, "depth topic", "a depth image topic (sensor_msgs/Image or "
                             "compressedDepth)", f"none among: {_listing(topics)}")
        if len(depths) > 1:
            raise InputError(path, "depth topic", "one depth topic (pick with --depth-topic)",
                             f"several: {_listing(depths)}")
        depth = depths[0].name
    if color is None:
        if len(colors) != 1:
            raise InputError(path, "colour topic", "one colour image topic (pick with "
                             "--color-topic)", f"{'several' if colors else 'none'}: "
                             f"{_listing(colors or images or topics)}")
        color = colors[0].name
    color_info = info or _info_for(color, infos)
    if color_info is None:
        raise InputError(path, "info topic", f"the CameraInfo of {color} (pick with "
                         "--info-topic)", f"CameraInfo topics: {infos or 'none'}")
    aligned = any(k in depth.lower() for k in ("aligned", "registered"))
    if (info is None and color_info == _info_for(depth, infos) and not aligned
            and "depth" in color_info.lower() and "depth" not in color.lower()):
        raise InputError(path, "info topic", f"the colour camera's CameraInfo for {color} "
                         "(pick with --info-topic)", f"only the depth camera's, {color_info}")
    units = next((t.name for t in topics if "depth units" in t.name.lower()), None)
    extr = {t.name.rsplit("/tf/", 1)[0]: t.name for t in topics
            if "/tf/" in t.name and t.msgtype == "geometry_msgs/msg/Transform"}
    return BagTopics(color, depth, color_info, _info_for(depth, infos), units, extr)


def bag_info(path: str | Path, **topic_args: str | None) -> dict[str, Any]:
    """Topics, types, counts, rates, time span, and what an import would read."""
    path = Path(path)
    reader = _open(path)
    try:
        topics = _topics(reader)
        span = max((reader.end_time - reader.start_time) / 1e9, 1e-9)
        out: dict[str, Any] = {
            "bag": str(path), "ros": 2 if reader.is2 else 1,
            "start_s": reader.start_time / 1e9, "duration_s": span,
            "topics": [{"topic": t.name, "type": t.msgtype, "count": t.count,
                        "rate_hz": t.count / span} for t in topics]}
        try:
            chosen = choose_topics(path, topics, **topic_args)
            out["import"] = {"color": chosen.color, "depth": chosen.depth,
                             "color_info": chosen.color_info, "depth_info": chosen.depth_info,
                             "frames": next(t.count for t in topics if t.name == chosen.color)}
        except InputError as err:
            out["import"] = {"error": str(err)}
        return out
    finally:
        reader.close()


def _stream_of(topic: str) -> str:
    """RealSense's stream prefix of a topic (``/device_0/sensor_0/Depth_0``)."""
    parts = topic.split("/")
    return "/".join(parts[:4]) if topic.startswith("/device_") else topic


def bags_in(path: Path) -> list[Path]:
    """The bags a path holds: itself when it is one, else the bags directly inside it."""
    path = Path(path)
    if is_bag(path):
        return [path]
    if not path.is_dir():
        return []
    return sorted(p for p in path.iterdir() if is_bag(p))
