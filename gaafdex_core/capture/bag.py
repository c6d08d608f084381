"""RGB-D frames from recordings: ROS 1 bags, ROS 2 bags (sqlite3 and MCAP) and RealSense
Viewer ``.bag`` files (ROS 1 bags with RealSense's topic names), read with ``rosbags``.

Topics are found by type (``sensor_msgs/Image``, ``CompressedImage``, ``CameraInfo``,
``tf2_msgs/TFMessage``) and name (depth topics say "depth"; infrared streams are not
colour); each image topic's camera info is the ``CameraInfo`` topic sharing its longest
namespace. When more than one colour or depth topic is found, the error lists every topic
with its type and count, and ``--color-topic`` / ``--depth-topic`` pick.

One pass over the bag reads each message once; only the picked frames are deserialised and
decoded (stamps are read from the message bytes). Colour frames are picked every N-th (or
nearest to given times from the bag's start) and paired with the depth whose header stamp is
nearest, within ``max_dt``. Depth that is not registered to colour (another frame id or
size) is re-projected into the colour camera with the extrinsic the bag carries
(``/tf_static`` or RealSense's ``…/tf/0``), else refused. With ``world_frame``,
``T_world_camera`` is looked up in ``/tf`` at the frame's stamp.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.capture.rgbd import CameraIntrinsics, RGBDCapture, safe_capture_id
from gaafdex_core.capture.ros import (
    TFBuffer,
    color_from_msg,
    depth_from_msg,
    header_stamp_ns,
    intrinsics_from_info,
    register_depth,
    transform_matrix,
)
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


@dataclass
class _Pick:
    """A picked colour frame waiting for its nearest depth."""

    raw: bytes
    stamp: int
    bag_time: int
    depth: tuple[bytes, int] | None = None


def read_bag(path: str | Path, *, color_topic: str | None = None,
             depth_topic: str | None = None, info_topic: str | None = None,
             every: int | None = None, at: Sequence[float] | None = None,
             max_dt: float = 0.02, world_frame: str | None = None
             ) -> tuple[list[RGBDCapture], list[str]]:
    """The picked frames as captures (named ``<bag stem>_<stamp ns>``), and notes for the
    user (distortion, registration)."""
    path = Path(path)
    if every is not None and every < 1:
        raise InputError(None, "--every", "an integer ≥ 1", every)
    reader = _open(path)
    try:
        return _read(reader, path, choose_topics(path, _topics(reader), color=color_topic,
                                                 depth=depth_topic, info=info_topic),
                     every if at is None else None, at, max_dt, world_frame)
    finally:
        reader.close()


def _read(reader: Any, path: Path, tp: BagTopics, every: int | None,
          at: Sequence[float] | None, max_dt: float, world_frame: str | None
          ) -> tuple[list[RGBDCapture], list[str]]:
    wanted = {tp.color, tp.depth, tp.color_info, tp.depth_info, tp.depth_units,
              "/tf", "/tf_static", *tp.extrinsics.values()} - {None}
    conns = [c for c in reader.connections if c.topic in wanted]
    max_dt_ns = int(max_dt * 1e9)
    picks: list[_Pick] = []
    nearest: dict[int, _Pick] = {}  # --at: the best colour frame for each time
    last_depth: tuple[bytes, int] | None = None
    infos: dict[str, Any] = {}
    tf, extr, units, n_color = TFBuffer(), {}, 0.001, 0
    for conn, bag_time, raw in reader.messages(connections=conns):
        topic = conn.topic
        if topic == tp.color:
            stamp = header_stamp_ns(raw)
            if at is None:
                if n_color % (every or 1) == 0:
                    picks.append(_Pick(bytes(raw), stamp, bag_time, last_depth))
            else:
                for i, t in enumerate(at):
                    want = reader.start_time + int(t * 1e9)
                    best = nearest.get(i)
                    if best is None or abs(bag_time - want) < abs(best.bag_time - want):
                        nearest[i] = _Pick(bytes(raw), stamp, bag_time, last_depth)
            n_color += 1
        elif topic == tp.depth:
            d = (bytes(raw), header_stamp_ns(raw))
            last_depth = d
            for p in [*picks, *nearest.values()]:
                if p.depth is None or abs(d[1] - p.stamp) < abs(p.depth[1] - p.stamp):
                    p.depth = d
        elif topic in (tp.color_info, tp.depth_info):
            if topic not in infos:
                infos[topic] = reader.deserialize(raw, conn.msgtype)
        elif topic in ("/tf", "/tf_static"):
            tf.add(reader.deserialize(raw, conn.msgtype), static=topic == "/tf_static")
        elif topic == tp.depth_units:
            units = float(reader.deserialize(raw, conn.msgtype).data)
        else:
            extr[_stream_of(topic)] = transform_matrix(reader.deserialize(raw, conn.msgtype))
    if at is not None:
        picks = [nearest[i] for i in sorted(nearest)]
    if not picks:
        raise InputError(path, tp.color, "colour frames to import", "no message on the topic")
    if tp.color_info not in infos:
        raise InputError(path, tp.color_info, "a CameraInfo message", "none in the bag")
    return _frames(reader, path, tp, picks, infos, tf, extr, units, max_dt_ns, world_frame)


def _frames(reader: Any, path: Path, tp: BagTopics, picks: list[_Pick],
            infos: dict[str, Any], tf: TFBuffer, extr: dict[str, np.ndarray], units: float,
            max_dt_ns: int, world_frame: str | None) -> tuple[list[RGBDCapture], list[str]]:
    types = {c.topic: c.msgtype for c in reader.connections}
    src_c, src_d = f"{path}:{tp.color}", f"{path}:{tp.depth}"
    color_intr, D = intrinsics_from_info(infos[tp.color_info], f"{path}:{tp.color_info}")
    notes = []
    if any(abs(x) > 1e-12 for x in D) and "rect" not in tp.color.lower():
        notes.append(f"{tp.color}: its CameraInfo has distortion D={D} and the topic is not "
                     "rectified; the intrinsics are K's and the distortion is not undone")
    depth_intr = None
    if tp.depth_info and tp.depth_info in infos:
        depth_intr = intrinsics_from_info(infos[tp.depth_info], f"{path}:{tp.depth_info}")[0]
    out = []
    for p in picks:
        if p.depth is None or abs(p.depth[1] - p.stamp) > max_dt_ns:
            gap = "no depth message" if p.depth is None else \
                f"the nearest depth {abs(p.depth[1] - p.stamp) / 1e6:.1f} ms away"
            raise InputError(path, "--max-dt", f"a depth frame on {tp.depth} within "
                             f"{max_dt_ns / 1e6:g} ms of the colour frame at "
                             f"{p.stamp / 1e9:.3f} s", gap)
        cmsg = reader.deserialize(p.raw, types[tp.color])
        dmsg = reader.deserialize(p.depth[0], types[tp.depth])
        color = color_from_msg(cmsg, src_c)
        depth = depth_from_msg(dmsg, src_d, units)
        if (color.shape[1], color.shape[0]) != (color_intr.width, color_intr.height):
            raise InputError(src_c, "width/height", f"the CameraInfo's {color_intr.width}×"
                             f"{color_intr.height}", f"{color.shape[1]}×{color.shape[0]}")
        cframe, dframe = str(cmsg.header.frame_id), str(dmsg.header.frame_id)
        if cframe != dframe or depth.shape != color.shape[:2]:
            depth, note = _register(path, tp, depth, depth_intr, color_intr, cframe, dframe,
                                    tf, extr, p.stamp)
            if note not in notes:
                notes.append(note)
        T = np.eye(4)
        if world_frame:
            found = tf.lookup(world_frame, cframe, p.stamp)
            if found is None:
                raise InputError(path, "--world-frame", f"a /tf chain from {world_frame} to the "
                                 f"colour frame {cframe!r} at {p.stamp / 1e9:.3f} s",
                                 f"frames known: {sorted(_frames_of(tf))}")
            T = found
        origin = {"bag": str(path.resolve()), "stamp_ns": p.stamp,
                  "time_s": (p.bag_time - reader.start_time) / 1e9,
                  "color_topic": tp.color, "depth_topic": tp.depth,
                  "depth_stamp_ns": p.depth[1], "frame_id": cframe}
        out.append(RGBDCapture(color, depth, color_intr, T,
                               capture_id=safe_capture_id(f"{path.stem}_{p.stamp}"),
                               source=src_c, depth_source=src_d, origin=origin))
    return out, notes


def _frames_of(tf: TFBuffer) -> set[str]:
    return {f for key in (*tf.static, *tf.dynamic) for f in key}


def _register(path: Path, tp: BagTopics, depth: np.ndarray,
              depth_intr: CameraIntrinsics | None, color_intr: CameraIntrinsics,
              cframe: str, dframe: str, tf: TFBuffer, extr: dict[str, np.ndarray],
              t_ns: int) -> tuple[np.ndarray, str]:
    what = (f"depth on {tp.depth} (frame {dframe!r}, {depth.shape[1]}×{depth.shape[0]}) is "
            f"not registered to colour (frame {cframe!r}, {color_intr.width}×"
            f"{color_intr.height})")
    if depth_intr is None:
        raise InputError(path, "depth info", f"the depth camera's CameraInfo, since {what}",
                         "none found")
    T = tf.lookup(cframe, dframe, t_ns) if cframe and dframe else None
    how = "/tf_static"
    if T is None and _stream_of(tp.color) in extr and _stream_of(tp.depth) in extr:
        T = np.linalg.inv(extr[_stream_of(tp.color)]) @ extr[_stream_of(tp.depth)]
        how = "RealSense's extrinsics"
    if T is None:
        raise InputError(path, "extrinsics", f"a transform between the depth and colour "
                         f"cameras (/tf_static or RealSense's …/tf/0), since {what}", "none")
    return (register_depth(depth, depth_intr, color_intr, T),
            f"{what}: registered to colour with {how}")



def import_bag(path: str | Path, out: str | Path, **kwargs: Any) -> tuple[list[Path], list[str]]:
    """Write each picked frame as a capture folder under ``out`` (named by the bag's stem and
    the frame's stamp); returns the folders and the notes."""
    from gaafdex_core.capture.folder import save_capture

    captures, notes = read_bag(path, **kwargs)
    return [save_capture(c, Path(out) / c.capture_id) for c in captures], notes


def bags_in(path: Path) -> list[Path]:
    """The bags a path holds: itself when it is one, else the bags directly inside it."""
    path = Path(path)
    if is_bag(path):
        return [path]
    if not path.is_dir():
        return []
    return sorted(p for p in path.iterdir() if is_bag(p))


def frames_cache(bags: Sequence[Path], cache: Path, *, every: int) -> Path:
    """Each bag's frames (every ``every``-th) as capture folders in ``cache`` (flat: the names
    carry the bag's stem); a bag already imported with the same size, time and ``every`` is
    not read again. Returns ``cache``."""
    import json

    from gaafdex_core.io import write_json

    cache.mkdir(parents=True, exist_ok=True)
    for bag in bags:
        st = bag.stat() if bag.is_file() else (bag / "metadata.yaml").stat()
        stamp = {"bag": str(bag.resolve()), "size": st.st_size, "mtime_ns": st.st_mtime_ns,
                 "every": every}
        done = cache / f".{safe_capture_id(bag.stem)}.imported.json"
        if done.exists() and json.loads(done.read_text()) == stamp:
            continue
        import_bag(bag, cache, every=every)
        write_json(done, stamp)
    return cache
