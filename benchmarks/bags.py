"""Benchmark: importing frames from a recording, and the bags the tests write.

``python benchmarks/bags.py [--frames 300] [--every 30]`` writes a ROS 1 bag of ``--frames``
640×480 colour + depth frames at 30 Hz (raw ``rgb8`` + ``16UC1``, depth 10 ms after colour,
camera infos, a ``/tf`` chain) from a sample scene with rosbags' own writer, then times
``gaafdex capture import BAG --every N`` (median of 3), and measures the peak memory of an
import that picks more and more of the frames (it should stay flat: frames are streamed),
and prints the tables.

:func:`write_bag` is what the tests use to write real bags in every layout the importer
reads: ROS 1, ROS 2 sqlite3, ROS 2 MCAP, and the RealSense Viewer's topic names.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import struct
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from gaafdex_core.capture import RGBDCapture, import_capture
from gaafdex_core.io import encode_image

LAYOUTS = ("ros1", "ros2-sqlite3", "ros2-mcap", "realsense")
#: the camera's pose in the world as the tests' /tf chain gives it: world → base → camera
T_WORLD_BASE = np.array([[0.0, -1.0, 0.0, 0.40], [1.0, 0.0, 0.0, -0.10],
                         [0.0, 0.0, 1.0, 0.05], [0.0, 0.0, 0.0, 1.0]])


def _T_base_camera(t_s: float) -> np.ndarray:
    """A camera on an arm that moves slowly (so /tf must be read at the frame's time)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [2.2, 0.05 * t_s, 0.1]).as_matrix()
    T[:3, 3] = [0.3 + 0.02 * t_s, 0.0, 0.6]
    return T


def expected_T_world_camera(t_s: float) -> np.ndarray:
    """What the importer should find at a frame's time."""
    return T_WORLD_BASE @ _T_base_camera(t_s)


def write_bag(path: Path, capture: RGBDCapture, *, layout: str = "ros1", frames: int = 3,
              hz: float = 30.0, skew_s: float = 0.010, compressed: bool = False,
              start_ns: int = 1_700_000_000_000_000_000, depth_frame: str | None = None,
              T_color_depth: np.ndarray | None = None) -> Path:
    """A real bag of ``frames`` copies of ``capture`` (colour then depth ``skew_s`` later),
    camera infos, ``/tf`` (base → camera, moving) and ``/tf_static`` (world → base).
    ``depth_frame``: the depth's own frame id (default the colour's); ``T_color_depth``:
    the extrinsic between them, written to ``/tf_static`` (RealSense: ``…/tf/0``)."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    ros1 = layout in ("ros1", "realsense")
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.types:  # rosbags' Noetic store lacks tf2_msgs
        from rosbags.typesys import get_types_from_msg

        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                       "tf2_msgs/msg/TFMessage"))
    T = ts.types
    if ros1:
        writer: Any = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if layout == "ros2-mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    if layout == "realsense":
        topics = {"color": "/device_0/sensor_1/Color_0/image/data",
                  "color_info": "/device_0/sensor_1/Color_0/info/camera_info",
                  "depth": "/device_0/sensor_0/Depth_0/image/data",
                  "depth_info": "/device_0/sensor_0/Depth_0/info/camera_info"}
    else:
        topics = {"color": "/camera/color/image_raw" + ("/compressed" if compressed else ""),
                  "color_info": "/camera/color/camera_info",
                  "depth": "/camera/aligned_depth_to_color/image_raw"
                  + ("/compressedDepth" if compressed else ""),
                  "depth_info": "/camera/aligned_depth_to_color/camera_info"}
    image_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
    with writer:
        conn = {k: writer.add_connection(v, image_type if k in ("color", "depth")
                                         else "sensor_msgs/msg/CameraInfo", typestore=ts)
                for k, v in topics.items()}
        tf = writer.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=ts)
        tf_static = writer.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=ts)
        if layout == "realsense":
            units = writer.add_connection("/device_0/sensor_0/option/Depth Units/value",
                                          "std_msgs/msg/Float32", typestore=ts)
            writer.write(units, start_ns, ser(T["std_msgs/msg/Float32"](data=0.001),
                                                        "std_msgs/msg/Float32"))

        def header(t_ns: int, frame: str) -> Any:
            sec, nsec = divmod(t_ns, 1_000_000_000)
            stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
            if ros1:
                return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
            return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

        def tfs(t: int, parent: str, child: str, M: np.ndarray) -> Any:
            q = Rotation.from_matrix(M[:3, :3]).as_quat()
            tr = T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=M[0, 3], y=M[1, 3], z=M[2, 3]),
                rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))
            return T["geometry_msgs/msg/TransformStamped"](header=header(t, parent),
                                                           child_frame_id=child, transform=tr)

        frame = "camera_color_optical_frame"
        dframe = depth_frame or frame
        static = [tfs(start_ns, "world", "base_link", T_WORLD_BASE)]
        if T_color_depth is not None and layout != "realsense":
            static.append(tfs(start_ns, frame, dframe, T_color_depth))
        writer.write(tf_static, start_ns, ser(T["tf2_msgs/msg/TFMessage"](
            transforms=static), "tf2_msgs/msg/TFMessage"))
        if T_color_depth is not None and layout == "realsense":  # each stream → reference
            for stream, M in (("/device_0/sensor_0/Depth_0", np.eye(4)),
                              ("/device_0/sensor_1/Color_0", np.linalg.inv(T_color_depth))):
                c = writer.add_connection(f"{stream}/tf/0", "geometry_msgs/msg/Transform",
                                          typestore=ts)
                writer.write(c, start_ns, ser(tfs(start_ns, "", "", M).transform,
                                                        "geometry_msgs/msg/Transform"))
        intr = capture.intrinsics
        K = np.array([intr.fx, 0, intr.cx, 0, intr.fy, intr.cy, 0, 0, 1], dtype=np.float64)
        info_kw = {"height": intr.height, "width": intr.width, "distortion_model": "plumb_bob",
                   "binning_x": 0, "binning_y": 0,
                   "roi": T["sensor_msgs/msg/RegionOfInterest"](
                       x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)}
        mats = {("D" if ros1 else "d"): np.zeros(5), ("K" if ros1 else "k"): K,
                ("R" if ros1 else "r"): np.eye(3).ravel(),
                ("P" if ros1 else "p"): np.array([intr.fx, 0, intr.cx, 0, 0, intr.fy,
                                                  intr.cy, 0, 0, 0, 1, 0], dtype=np.float64)}
        mm = np.where(np.isfinite(capture.depth_m), np.round(capture.depth_m * 1000), 0
                      ).astype(np.uint16)
        color_data = depth_data = None
        if compressed:
            color_data = np.frombuffer(encode_image(capture.color, ".png"), np.uint8)
            png = encode_image(mm, ".png")
            depth_data = np.frombuffer(struct.pack("<iff", 0, 0.0, 0.0) + png, np.uint8)
        skew_ns = round(skew_s * 1e9)
        for i in range(frames):
            t = start_ns + round(i * 1e9 / hz)
            for key, stamp, f in (("color_info", t, frame), ("depth_info", t + skew_ns, dframe)):
                msg = T["sensor_msgs/msg/CameraInfo"](header=header(stamp, f), **info_kw,
                                                      **mats)
                writer.write(conn[key], stamp, ser(msg, "sensor_msgs/msg/CameraInfo"))
            writer.write(tf, t, ser(T["tf2_msgs/msg/TFMessage"](transforms=[
                tfs(t, "base_link", frame, _T_base_camera((t - start_ns) / 1e9))]),
                "tf2_msgs/msg/TFMessage"))
            for key, stamp in (("color", t), ("depth", t + skew_ns)):
                f = frame if key == "color" else dframe
                if compressed:
                    fmt = "rgb8; png compressed rgb8" if key == "color" else \
                        "16UC1; compressedDepth png"
                    msg = T["sensor_msgs/msg/CompressedImage"](
                        header=header(stamp, f), format=fmt,
                        data=color_data if key == "color" else depth_data)
                elif key == "color":
                    msg = T["sensor_msgs/msg/Image"](
                        header=header(stamp, frame), height=intr.height, width=intr.width,
                        encoding="rgb8", is_bigendian=0, step=intr.width * 3,
                        data=capture.color.reshape(-1))
                else:
                    msg = T["sensor_msgs/msg/Image"](
                        header=header(stamp, f), height=intr.height, width=intr.width,
                        encoding="mono16" if layout == "realsense" else "16UC1",
                        is_bigendian=0, step=intr.width * 2, data=mm.view(np.uint8).reshape(-1))
                writer.write(conn[key], stamp, ser(msg, image_type))
    return path


def _peak_rss_of_import(bag: Path, out: Path, every: int) -> tuple[int, float]:
    """Frames imported and the peak RSS (MB) of a fresh process importing ``bag``."""
    import json
    import subprocess
    import sys

    code = ("import json, resource, sys; from pathlib import Path; "
            "from gaafdex_core.capture.bag_import import import_bag; "
            "f, _ = import_bag(Path(sys.argv[1]), Path(sys.argv[2]), every=int(sys.argv[3])); "
            "print(json.dumps([len(f), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss]))")
    done = subprocess.run([sys.executable, "-c", code, str(bag), str(out), str(every)],
                          check=True, capture_output=True, text=True)
    frames, kb = json.loads(done.stdout.strip().splitlines()[-1])
    return frames, kb / 1024


def main() -> None:
    from gaafdex_core.assets import sample_scenes_dir
    from gaafdex_core.capture.bag_import import import_bag

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--every", type=int, default=30)
    ap.add_argument("--memory-every", type=int, nargs="+", default=[30, 3, 1],
                    help="peak memory of an import picking every N-th frame, for each N")
    args = ap.parse_args()
    capture = import_capture(sample_scenes_dir() / "real_blue_mug")
    work = Path(tempfile.mkdtemp(prefix="gaafdex_bag_"))
    try:
        t = time.perf_counter()
        bag = write_bag(work / "rec.bag", capture, frames=args.frames)
        write_s = time.perf_counter() - t
        runs = []
        for i in range(3):
            out = work / f"out{i}"
            t = time.perf_counter()
            folders, _ = import_bag(bag, out, every=args.every)
            runs.append(time.perf_counter() - t)
            shutil.rmtree(out)
        size = bag.stat().st_size / 1e6
        print(f"| bag ({capture.width}×{capture.height}) | frames | size | written in | "
              f"import --every {args.every} (median of 3) | capture folders |")
        print("|---|---|---|---|---|---|")
        print(f"| ROS 1, rgb8 + 16UC1 | {args.frames} | {size:.0f} MB | {write_s:.1f} s | "
              f"{statistics.median(runs):.2f} s | {len(folders)} |")
        print()
        print("| import (fresh process) | frames picked | peak RSS |")
        print("|---|---|---|")
        for every in args.memory_every:
            out = work / f"mem{every}"
            frames, mb = _peak_rss_of_import(bag, out, every)
            print(f"| --every {every} | {frames} | {mb:.0f} MB |")
            shutil.rmtree(out)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
