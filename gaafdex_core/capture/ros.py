"""ROS messages as capture data: images (raw, compressed, compressedDepth) as arrays,
``CameraInfo`` as intrinsics, ``/tf`` as a transform buffer, and depth registered to the
colour camera when the bag's depth is not.

Every error names the bag, the topic and the field (``source`` is ``BAG:TOPIC``).
"""

from __future__ import annotations

import bisect
import math
import struct
from collections import defaultdict
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from gaafdex_core.capture.rgbd import CameraIntrinsics
from gaafdex_core.errors import InputError
from gaafdex_core.io import decode_image_bytes

COLOR_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")


def header_stamp_ns(raw: bytes | memoryview) -> int:
    """A Header-first message's stamp without deserialising it: ROS 1 puts ``seq`` then
    ``secs, nsecs`` at bytes 4–12; CDR puts its 4-byte encapsulation then ``sec, nanosec``."""
    sec, nsec = struct.unpack_from("<iI", raw, 4)
    return int(sec) * 1_000_000_000 + int(nsec)


def stamp_ns(header: Any) -> int:
    """A deserialised header's stamp in nanoseconds (ROS 1 ``secs``, ROS 2 ``sec``)."""
    t = header.stamp
    sec = getattr(t, "sec", getattr(t, "secs", 0))
    nsec = getattr(t, "nanosec", getattr(t, "nsecs", 0))
    return int(sec) * 1_000_000_000 + int(nsec)


def _raw_array(msg: Any, source: str, dtype: np.dtype, channels: int) -> np.ndarray:
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    row = w * channels * np.dtype(dtype).itemsize
    if h <= 0 or w <= 0 or step < row or data.size < step * h:
        raise InputError(source, "data", f"{h} rows of {step} bytes ({w}×{h} "
                         f"{msg.encoding})", f"{data.size} bytes")
    rows = data[:step * h].reshape(h, step)[:, :row]
    arr = np.ascontiguousarray(rows).view(
        np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<"))
    return arr.reshape(h, w, channels) if channels > 1 else arr.reshape(h, w)


def color_from_msg(msg: Any, source: str) -> np.ndarray:
    """A ``sensor_msgs/Image`` or ``CompressedImage`` as H×W×3 uint8 RGB."""
    if hasattr(msg, "format"):  # CompressedImage: JPEG or PNG, whatever the format says
        img = decode_image_bytes(bytes(np.asarray(msg.data, dtype=np.uint8)), source,
                                 field_name="data", what="JPEG or PNG data")
        if img.dtype != np.uint8:
            raise InputError(source, "data", "an 8-bit colour image", f"{img.dtype} pixels")
        return np.ascontiguousarray(np.repeat(img[:, :, None], 3, 2) if img.ndim == 2
                                    else img[:, :, :3])
    enc = str(msg.encoding)
    if enc not in COLOR_ENCODINGS:
        raise InputError(source, "encoding", f"a colour encoding ({', '.join(COLOR_ENCODINGS)})",
                         enc)
    channels = {"mono8": 1, "rgb8": 3, "bgr8": 3}.get(enc, 4)
    arr = _raw_array(msg, source, np.dtype(np.uint8), channels)
    if channels == 1:
        return np.ascontiguousarray(np.repeat(arr[:, :, None], 3, 2))
    rgb = arr[:, :, :3]
    return np.ascontiguousarray(rgb[:, :, ::-1] if enc.startswith("bgr") else rgb)


def depth_from_msg(msg: Any, source: str, units_m: float = 0.001) -> np.ndarray:
    """A depth ``Image`` (16UC1/mono16 in ``units_m``, 32FC1 in metres) or a
    ``compressedDepth`` CompressedImage as H×W float32 metres (NaN invalid)."""
    if hasattr(msg, "format"):
        return _compressed_depth(msg, source, units_m)
    enc = str(msg.encoding)
    if enc not in DEPTH_ENCODINGS:
        raise InputError(source, "encoding", f"a depth encoding ({', '.join(DEPTH_ENCODINGS)})",
                         enc)
    if enc == "32FC1":
        depth = _raw_array(msg, source, np.dtype(np.float32), 1).astype(np.float32)
    else:
        raw = _raw_array(msg, source, np.dtype(np.uint16), 1)
        depth = raw.astype(np.float32) * np.float32(units_m)
        depth[raw == 0] = np.nan
    depth[~(np.isfinite(depth) & (depth > 0))] = np.nan
    return depth


def _compressed_depth(msg: Any, source: str, units_m: float) -> np.ndarray:
    """image_transport's compressedDepth: a 12-byte header (format, quantisation A, B), then
    a PNG of the 16-bit depth (16UC1) or of quantised inverse depth (32FC1)."""
    fmt = str(msg.format)
    data = bytes(np.asarray(msg.data, dtype=np.uint8))
    if "compressedDepth" not in fmt or len(data) < 12:
        raise InputError(source, "format", "a compressedDepth image ('16UC1; compressedDepth "
                         "png') for depth", fmt)
    _, quant_a, quant_b = struct.unpack_from("<iff", data, 0)
    img = decode_image_bytes(data[12:], source, field_name="data", what="a PNG after the "
                             "compressedDepth header")
    if img.ndim != 2 or img.dtype != np.uint16:
        raise InputError(source, "data", "a 16-bit single-channel depth PNG",
                         f"{img.dtype} of shape {img.shape}")
    if fmt.startswith("32FC1"):
        with np.errstate(divide="ignore"):
            depth = (quant_a / (img.astype(np.float32) - quant_b)).astype(np.float32)
        depth[img == 0] = np.nan
    else:
        depth = img.astype(np.float32) * np.float32(units_m)
        depth[img == 0] = np.nan
    depth[~(np.isfinite(depth) & (depth > 0))] = np.nan
    return depth


def intrinsics_from_info(msg: Any, source: str) -> tuple[CameraIntrinsics, list[float]]:
    """``CameraInfo`` → intrinsics (from K) and the distortion coefficients D."""
    K = np.asarray(getattr(msg, "k", getattr(msg, "K", None)), dtype=np.float64)
    D = [float(x) for x in np.asarray(getattr(msg, "d", getattr(msg, "D", [])))]
    if K.size != 9:
        raise InputError(source, "K", "a 3×3 camera matrix (9 numbers)", K.tolist())
    intr = CameraIntrinsics.from_K(K.reshape(3, 3), int(msg.width), int(msg.height),
                                   source=source, field_name="K")
    return intr, D


def transform_matrix(t: Any, source: str | None = None) -> np.ndarray:
    """A ``geometry_msgs/Transform`` as a 4×4; a quaternion that is zero, not finite or far
    from unit length, or a translation that is not finite, is an :class:`InputError`."""
    try:
        q = np.array([t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w], np.float64)
        xyz = np.array([t.translation.x, t.translation.y, t.translation.z], np.float64)
    except (AttributeError, TypeError, ValueError):
        raise InputError(source, "transform", "a geometry_msgs/Transform", repr(t)) from None
    norm = float(np.linalg.norm(q)) if np.isfinite(q).all() else math.nan
    if not 0.5 < norm < 1.5:  # math.nan fails too
        raise InputError(source, "rotation", "a unit quaternion (x, y, z, w)", q.tolist())
    if not np.isfinite(xyz).all():
        raise InputError(source, "translation", "three finite numbers", xyz.tolist())
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q / norm).as_matrix()
    T[:3, 3] = xyz
    return T


class TFBuffer:
    """``/tf`` and ``/tf_static`` edges (parent → child) over time; :meth:`lookup` chains
    them, interpolating each dynamic edge at the asked time (linear, slerp)."""

    def __init__(self) -> None:
        self.static: dict[tuple[str, str], np.ndarray] = {}
        self.dynamic: dict[tuple[str, str], list[tuple[int, np.ndarray]]] = defaultdict(list)

    def add(self, msg: Any, *, static: bool, source: str | None = None) -> None:
        """Every ``TransformStamped`` of a ``tf2_msgs/TFMessage`` (a bad one named)."""
        for n, ts in enumerate(getattr(msg, "transforms", None) or []):
            where = f"{source}[{n}]" if source else None
            try:
                key = (str(ts.header.frame_id).lstrip("/"),
                       str(ts.child_frame_id).lstrip("/"))
                T = transform_matrix(ts.transform, where)
                stamp = stamp_ns(ts.header)
            except (AttributeError, TypeError, ValueError) as err:
                if isinstance(err, InputError):
                    raise
                raise InputError(where, "transforms", "TransformStamped messages",
                                 f"{type(err).__name__}: {err}") from None
            if static:
                self.static[key] = T
            else:  # kept in time order
                bisect.insort(self.dynamic[key], (stamp, T), key=lambda s: s[0])

    def _edge(self, key: tuple[str, str], t_ns: int, max_gap_ns: int) -> np.ndarray | None:
        if key in self.static:
            return self.static[key]
        samples = self.dynamic.get(key, [])
        if not samples:
            return None
        times = np.array([s[0] for s in samples])
        i = int(np.searchsorted(times, t_ns))
        if i == 0 or i == len(samples):
            j = 0 if i == 0 else len(samples) - 1
            return samples[j][1] if abs(times[j] - t_ns) <= max_gap_ns else None
        (t0, A), (t1, B) = samples[i - 1], samples[i]
        a = (t_ns - t0) / max(t1 - t0, 1)
        R = Slerp([0, 1], Rotation.from_matrix([A[:3, :3], B[:3, :3]]))(a).as_matrix()
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, (1 - a) * A[:3, 3] + a * B[:3, 3]
        return T

    def lookup(self, target: str, source: str, t_ns: int, *, max_gap_ns: int = 100_000_000
               ) -> np.ndarray | None:
        """``T_target_source`` at ``t_ns``, or None when the frames are not connected then."""
        target, source = target.lstrip("/"), source.lstrip("/")
        edges = set(self.static) | set(self.dynamic)
        graph: dict[str, list[tuple[str, tuple[str, str], bool]]] = defaultdict(list)
        for p, c in edges:
            graph[p].append((c, (p, c), True))
            graph[c].append((p, (p, c), False))
        best: dict[str, np.ndarray] = {target: np.eye(4)}
        todo = [target]
        while todo:
            frame = todo.pop(0)
            for nxt, key, forward in graph[frame]:
                if nxt in best:
                    continue
                T = self._edge(key, t_ns, max_gap_ns)
                if T is None:
                    continue
                best[nxt] = best[frame] @ (T if forward else np.linalg.inv(T))
                todo.append(nxt)
        return best.get(source)


def register_depth(depth_m: np.ndarray, depth_intr: CameraIntrinsics,
                   color_intr: CameraIntrinsics, T_color_depth: np.ndarray) -> np.ndarray:
    """Depth re-projected into the colour camera (its size), nearest surface per pixel."""
    v, u = np.nonzero(np.isfinite(depth_m))
    z = depth_m[v, u].astype(np.float64)
    pts = np.stack([(u - depth_intr.cx) / depth_intr.fx * z,
                    (v - depth_intr.cy) / depth_intr.fy * z, z], axis=1)
    pc = pts @ T_color_depth[:3, :3].T + T_color_depth[:3, 3]
    out = np.full((color_intr.height, color_intr.width), np.inf)
    ok = pc[:, 2] > 1e-6
    pc = pc[ok]
    uc = np.round(pc[:, 0] / pc[:, 2] * color_intr.fx + color_intr.cx).astype(np.int64)
    vc = np.round(pc[:, 1] / pc[:, 2] * color_intr.fy + color_intr.cy).astype(np.int64)
    inside = (uc >= 0) & (uc < color_intr.width) & (vc >= 0) & (vc < color_intr.height)
    np.minimum.at(out, (vc[inside], uc[inside]), pc[inside, 2])
    out[~np.isfinite(out)] = np.nan
    return out.astype(np.float32)
