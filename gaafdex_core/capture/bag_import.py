"""Frames from a bag, in two passes: the first reads every image's stamp from its bytes (no image
is decoded) and the small messages (camera infos, /tf, RealSense's extrinsics and depth
units), and pairs every picked colour frame with its depth (a gap over ``max_dt`` is refused
before anything is written); the second decodes the picked frames one at a time, so memory
does not grow with their number. Header stamps that are zero or repeat are replaced by the
bag's receive times, with a note. Depth that is not registered to colour is re-projected with
the extrinsic the bag carries, else refused; with ``world_frame``, ``T_world_camera`` is
looked up in ``/tf`` at the frame's stamp. A bag that breaks off or does not decode, and
every field of the wrong kind, is an :class:`InputError` naming the bag, the topic and the
field."""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.capture.bag import BagTopics, _open, _stream_of, _topics, choose_topics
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

MAX_BAG_S = 1e7  # the longest --at time taken (about 116 days)


@dataclass
class _Index:
    """What the first pass learns: every colour and depth message's stamp and bag time (in
    the bag's order), the camera infos, /tf, RealSense's extrinsics and depth units."""

    color: list[tuple[int, int]] = field(default_factory=list)  # (header stamp, bag time)
    depth: list[tuple[int, int]] = field(default_factory=list)
    infos: dict[str, Any] = field(default_factory=dict)
    tf: TFBuffer = field(default_factory=TFBuffer)
    extr: dict[str, np.ndarray] = field(default_factory=dict)
    units: float = 0.001


def _check_times(every: int | None, at: Sequence[float] | None, max_dt: float) -> None:
    if every is not None and (isinstance(every, bool) or not isinstance(every, int)
                              or every < 1):
        raise InputError(None, "--every", "an integer ≥ 1", every)
    for t in at or ():
        if not (isinstance(t, (int, float)) and math.isfinite(t) and 0 <= t <= MAX_BAG_S):
            raise InputError(None, "--at", f"seconds from the bag's start, 0…{MAX_BAG_S:g}", t)
    if not (isinstance(max_dt, (int, float)) and math.isfinite(max_dt) and 0 < max_dt <= 10):
        raise InputError(None, "--max-dt", "a gap in seconds, > 0 and at most 10", max_dt)


def iter_bag(path: str | Path, *, color_topic: str | None = None,
             depth_topic: str | None = None, info_topic: str | None = None,
             every: int | None = None, at: Sequence[float] | None = None,
             max_dt: float = 0.02, world_frame: str | None = None,
             notes: list[str] | None = None) -> Iterator[RGBDCapture]:
    """The picked frames one at a time (named ``<bag stem>_<stamp ns>``), decoded as they are
    reached, so memory does not grow with the number of frames; notes for the user
    (distortion, registration, stamps) are appended to ``notes``. Every frame is paired with
    its depth before the first one is yielded (a gap over ``max_dt`` is refused up front)."""
    path = Path(path)
    _check_times(every, at, max_dt)
    reader = _open(path)
    try:
        tp = choose_topics(path, _topics(reader), color=color_topic, depth=depth_topic,
                           info=info_topic)
        index = _index(reader, path, tp)
        picks, said = _pairs(reader, path, tp, index, every if at is None else None, at,
                             int(max_dt * 1e9))
        frames = _Frames(reader, path, tp, index, world_frame)
        out = notes if notes is not None else []
        out.extend(n for n in [*said, *frames.notes] if n not in out)
        for capture in frames.decode(picks):
            out.extend(n for n in frames.notes if n not in out)
            yield capture
    finally:
        reader.close()


def read_bag(path: str | Path, **kwargs: Any) -> tuple[list[RGBDCapture], list[str]]:
    """Every picked frame as a capture (:func:`iter_bag`'s arguments), and the notes."""
    notes: list[str] = []
    return list(iter_bag(path, notes=notes, **kwargs)), notes


def _messages(reader: Any, path: Path, conns: list[Any]) -> Iterator[tuple[Any, int, bytes]]:
    """The bag's messages on ``conns``; a bag that breaks off or does not decode (a truncated
    file, a corrupt sqlite3 database) is an :class:`InputError` naming it."""
    it = iter(reader.messages(connections=conns))
    n = 0
    while True:
        try:
            conn, bag_time, raw = next(it)
        except StopIteration:
            return
        except Exception as err:  # rosbags, sqlite3, mcap and zlib each raise their own
            raise InputError(path, None, "a readable ROS 1 / ROS 2 bag",
                             f"{type(err).__name__} after {n} messages: {err}") from None
        n += 1
        yield conn, bag_time, raw


def _decode(reader: Any, raw: bytes, conn: Any, path: Path) -> Any:
    """A message deserialised (its definition may be garbage or redefined)."""
    try:
        return reader.deserialize(raw, conn.msgtype)
    except Exception as err:  # rosbags' deserialisers raise whatever the bytes provoke
        raise InputError(f"{path}:{conn.topic}", "message", f"a {conn.msgtype} that "
                         "deserialises", f"{type(err).__name__}: {err}") from None


def _stamp(raw: bytes, conn: Any, path: Path) -> int:
    try:
        return header_stamp_ns(raw)
    except struct.error:
        raise InputError(f"{path}:{conn.topic}", "header", "a message that starts with a "
                         "header stamp", f"{len(raw)} bytes") from None


def _index(reader: Any, path: Path, tp: BagTopics) -> _Index:
    """The first pass: stamps only for images (no image is decoded), the small messages."""
    wanted = {tp.color, tp.depth, tp.color_info, tp.depth_info, tp.depth_units,
              "/tf", "/tf_static", *tp.extrinsics.values()} - {None}
    idx = _Index()
    for conn, bag_time, raw in _messages(reader, path,
                                         [c for c in reader.connections if c.topic in wanted]):
        topic, src = conn.topic, f"{path}:{conn.topic}"
        if topic == tp.color:
            idx.color.append((_stamp(raw, conn, path), bag_time))
        elif topic == tp.depth:
            idx.depth.append((_stamp(raw, conn, path), bag_time))
        elif topic in (tp.color_info, tp.depth_info):
            if topic not in idx.infos:
                idx.infos[topic] = _decode(reader, raw, conn, path)
        elif topic in ("/tf", "/tf_static"):
            idx.tf.add(_decode(reader, raw, conn, path), static=topic == "/tf_static",
                       source=src)
        elif topic == tp.depth_units:
            value = getattr(_decode(reader, raw, conn, path), "data", None)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not (math.isfinite(value) and 0 < value <= 1):
                raise InputError(src, "data", "the depth unit in metres (a number, > 0, ≤ 1)",
                                 value)
            idx.units = float(value)
        else:
            idx.extr[_stream_of(topic)] = transform_matrix(_decode(reader, raw, conn, path),
                                                           src)
    if not idx.color:
        raise InputError(path, tp.color, "colour frames to import", "no message on the topic")
    if tp.color_info not in idx.infos:
        raise InputError(path, tp.color_info, "a CameraInfo message", "none in the bag")
    return idx


def _pairs(reader: Any, path: Path, tp: BagTopics, idx: _Index, every: int | None,
           at: Sequence[float] | None, max_dt_ns: int
           ) -> tuple[list[tuple[int, int, int]], list[str]]:
    """The picked colour frames, each with its nearest depth: (colour index, depth index,
    the stamp that names it); and a note when the header stamps cannot be used."""
    notes = []
    stamps = [s for s, _ in idx.color]
    by = 0  # pair and name by the header stamps …
    if any(s <= 0 for s in stamps) or len(set(stamps)) < len(stamps):
        by = 1  # … or, when they are zero or repeat, by the bag's receive times
        notes.append(f"{tp.color}: the header stamps are zero or repeat; frames are paired "
                     "with depth and named by the bag's receive times")
    times = [c[by] for c in idx.color]
    if at is None:
        chosen = list(range(0, len(times), every or 1))
    else:
        bag_t = np.array([c[1] for c in idx.color], dtype=np.float64)
        chosen = [int(np.argmin(np.abs(bag_t - (reader.start_time + t * 1e9)))) for t in at]
        chosen = list(dict.fromkeys(chosen))  # one frame asked twice is imported once
    depth_t = np.array([d[by] for d in idx.depth], dtype=np.int64)
    order = np.argsort(depth_t, kind="stable")
    sorted_t = depth_t[order]
    out = []
    for i in chosen:
        t = times[i]
        j = None
        if len(sorted_t):
            k = int(np.searchsorted(sorted_t, t))
            near = [m for m in (k - 1, k) if 0 <= m < len(sorted_t)]
            m = min(near, key=lambda m: abs(int(sorted_t[m]) - t))
            j = int(order[m])
        if j is None or abs(int(depth_t[j]) - t) > max_dt_ns:
            gap = "no depth message" if j is None else \
                f"the nearest depth {abs(int(depth_t[j]) - t) / 1e6:.1f} ms away"
            raise InputError(path, "--max-dt", f"a depth frame on {tp.depth} within "
                             f"{max_dt_ns / 1e6:g} ms of the colour frame at {t / 1e9:.3f} s",
                             gap)
        out.append((i, j, t))
    seen: dict[str, int] = {}
    for i, _, t in out:
        name = safe_capture_id(f"{path.stem}_{t}")
        if name in seen:
            raise InputError(path, tp.color, "frames with distinct stamps",
                             f"colour frames {seen[name]} and {i} both at {t} ns")
        seen[name] = i
    return out, notes


class _Frames:
    """The second pass: the picked colour frames and their depth, decoded one at a time."""

    def __init__(self, reader: Any, path: Path, tp: BagTopics, idx: _Index,
                 world_frame: str | None) -> None:
        self.reader, self.path, self.tp, self.idx = reader, path, tp, idx
        self.world_frame = world_frame
        self.color_intr, D = _intrinsics(idx.infos[tp.color_info], f"{path}:{tp.color_info}")
        self.notes = []
        if any(abs(x) > 1e-12 for x in D) and "rect" not in tp.color.lower():
            self.notes.append(f"{tp.color}: its CameraInfo has distortion D={D} and the topic "
                              "is not rectified; the intrinsics are K's and the distortion is "
                              "not undone")
        if tp.color_info == tp.depth_info:
            self.notes.append(f"{tp.color}: no CameraInfo of its own; the colour frames take "
                              f"{tp.color_info}'s intrinsics (the depth camera's: right only "
                              "when the depth is aligned to colour)")
        self.depth_intr = None
        if tp.depth_info and tp.depth_info in idx.infos:
            self.depth_intr = _intrinsics(idx.infos[tp.depth_info],
                                          f"{path}:{tp.depth_info}")[0]

    def decode(self, picks: list[tuple[int, int, int]]) -> Iterator[RGBDCapture]:
        """Each pick as a capture, in the order given; only the raw bytes of frames still
        waiting for their partner are held."""
        want_c: dict[int, list[int]] = {}
        want_d: dict[int, int] = {}
        for n, (i, j, _) in enumerate(picks):
            want_c.setdefault(i, []).append(n)
            want_d[j] = want_d.get(j, 0) + 1
        held_c: dict[int, bytes] = {}
        held_d: dict[int, tuple[bytes, Any]] = {}
        ready: dict[int, RGBDCapture] = {}
        next_out = 0
        conns = [c for c in self.reader.connections if c.topic in (self.tp.color, self.tp.depth)]
        ci = di = 0
        for conn, _, raw in _messages(self.reader, self.path, conns):
            if conn.topic == self.tp.color:
                if ci in want_c:
                    held_c[ci] = bytes(raw)
                ci += 1
            else:
                if di in want_d:
                    held_d[di] = (bytes(raw), conn)
                di += 1
            for n in [n for n, (i, j, _) in enumerate(picks)
                      if n >= next_out and n not in ready and i in held_c and j in held_d]:
                i, j, t = picks[n]
                ready[n] = self._capture(held_c[i], held_d[j], i, j, t)
                want_c[i].remove(n)
                if not want_c[i]:
                    del held_c[i]
                want_d[j] -= 1
                if not want_d[j]:
                    del held_d[j]
            while next_out in ready:
                yield ready.pop(next_out)
                next_out += 1
            if next_out == len(picks):
                return

    def _capture(self, color_raw: bytes, depth: tuple[bytes, Any], i: int, j: int, t: int
                 ) -> RGBDCapture:
        """Colour frame ``i`` with depth frame ``j``, named by ``t``."""
        tp, path, idx = self.tp, self.path, self.idx
        color_conn = next(c for c in self.reader.connections if c.topic == tp.color)
        src_c, src_d = f"{path}:{tp.color}", f"{path}:{tp.depth}"
        cmsg = _decode(self.reader, color_raw, color_conn, path)
        dmsg = _decode(self.reader, depth[0], depth[1], path)
        color = _checked(color_from_msg, cmsg, src_c)
        dep = _checked(depth_from_msg, dmsg, src_d, idx.units)
        ci = self.color_intr
        if (color.shape[1], color.shape[0]) != (ci.width, ci.height):
            raise InputError(src_c, "width/height", f"the CameraInfo's {ci.width}×"
                             f"{ci.height}", f"{color.shape[1]}×{color.shape[0]}")
        cframe = str(getattr(cmsg.header, "frame_id", ""))
        dframe = str(getattr(dmsg.header, "frame_id", ""))
        stamp, bag_time = idx.color[i]
        if cframe != dframe or dep.shape != color.shape[:2]:
            dep, note = _register(path, tp, dep, self.depth_intr, ci, cframe, dframe,
                                  idx.tf, idx.extr, stamp)
            if note not in self.notes:
                self.notes.append(note)
        T = np.eye(4)
        if self.world_frame:
            found = idx.tf.lookup(self.world_frame, cframe, stamp)
            if found is None:
                raise InputError(path, "--world-frame", f"a /tf chain from {self.world_frame} "
                                 f"to the colour frame {cframe!r} at {stamp / 1e9:.3f} s",
                                 f"frames known: {sorted(_frames_of(idx.tf))}")
            T = found
        origin = {"bag": str(path.resolve()), "stamp_ns": stamp,
                  "time_s": (bag_time - self.reader.start_time) / 1e9,
                  "color_topic": tp.color, "depth_topic": tp.depth,
                  "depth_stamp_ns": idx.depth[j][0], "frame_id": cframe}
        return RGBDCapture(color, dep, ci, T, capture_id=safe_capture_id(f"{path.stem}_{t}"),
                           source=src_c, depth_source=src_d, origin=origin)


def _checked(decode: Callable[..., np.ndarray], msg: Any, source: str, *args: Any
             ) -> np.ndarray:
    """An image message decoded; fields of the wrong type are named, not a traceback."""
    try:
        return decode(msg, source, *args)
    except InputError:
        raise
    except (TypeError, ValueError, AttributeError, OverflowError) as err:
        raise InputError(source, "image", "an image message with sane fields",
                         f"{type(err).__name__}: {err}") from None


def _intrinsics(msg: Any, source: str) -> tuple[CameraIntrinsics, list[float]]:
    try:
        return intrinsics_from_info(msg, source)
    except InputError:
        raise
    except (TypeError, ValueError, AttributeError, OverflowError) as err:
        raise InputError(source, "CameraInfo", "a CameraInfo with a numeric K, D, width and "
                         "height", f"{type(err).__name__}: {err}") from None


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
    the frame's stamp), one frame in memory at a time; returns the folders and the notes."""
    from gaafdex_core.capture.folder import save_capture

    notes: list[str] = []
    folders = [save_capture(c, Path(out) / c.capture_id)
               for c in iter_bag(path, notes=notes, **kwargs)]
    return folders, notes


def frames_cache(bags: Sequence[Path], cache: Path, *, every: int) -> Path:
    """Each bag's frames (every ``every``-th) as capture folders in ``cache`` (flat: the names
    carry the bag's stem); a bag already imported with the same size, time and ``every`` is
    not read again (a stamp file that cannot be read means: import again). Two bags with one
    stem (``x.bag`` and a ROS 2 folder ``x``) would name their frames alike: refused, naming
    both. Returns ``cache``."""
    import json

    from gaafdex_core.io import write_json

    stems: dict[str, Path] = {}
    for bag in bags:
        other = stems.setdefault(safe_capture_id(bag.stem), bag)
        if other != bag:
            raise InputError(bag, None, f"one bag per name (its frames are named after it), "
                             f"but {other} has the same stem", bag.stem)
    if cache.exists() and not cache.is_dir():
        raise InputError(cache, None, "a folder for the bags' frames", "a file")
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(cache, None, "a folder the bags' frames can be written to",
                         err.strerror or str(err)) from None
    for bag in bags:
        st = bag.stat() if bag.is_file() else (bag / "metadata.yaml").stat()
        stamp = {"bag": str(bag.resolve()), "size": st.st_size, "mtime_ns": st.st_mtime_ns,
                 "every": every}
        done = cache / f".{safe_capture_id(bag.stem)}.imported.json"
        try:
            if json.loads(done.read_text()) == stamp:
                continue
        except (OSError, ValueError):  # none yet, or unreadable: import again
            pass
        import_bag(bag, cache, every=every)
        write_json(done, stamp)
    return cache
