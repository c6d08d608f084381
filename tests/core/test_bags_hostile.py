"""Hostile bags (issue 32): truncated files, images of 3 bytes, garbage CameraInfo and /tf,
zero or NaN quaternions, redefined message types, unit fields of the wrong type, absurd
times, stamps that are zero or repeat, a colour camera without its CameraInfo — each one
line naming the bag, the topic and the field, or imported with a note; and the review app
on such bags and on a broken frame cache.

Each bag is a real one: written by rosbags' writer from a sample scene
(``benchmarks/bags.py``), then copied message by message with one message spoiled.
"""

import json
import math
import struct

import numpy as np
import pytest
from bags import write_bag
from conftest import SAMPLE_SCENES

from gaafdex_core.capture import import_capture
from gaafdex_core.capture.bag_import import frames_cache, read_bag
from gaafdex_core.cli import main
from gaafdex_core.errors import InputError


@pytest.fixture(scope="module")
def mug():
    return import_capture(SAMPLE_SCENES / "real_blue_mug")


@pytest.fixture(scope="module")
def good(tmp_path_factory, mug):
    return write_bag(tmp_path_factory.mktemp("good") / "rec.bag", mug, frames=3)


def typestore():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                   "tf2_msgs/msg/TFMessage"))
    return ts


def rewrite(src, dst, change=None, *, drop=(), rename=None, msgdef=None):
    """Copy a ROS 1 bag; ``change(topic, raw)`` gives each message's new bytes; topics in
    ``drop`` are left out; ``rename`` maps topics to new names; ``msgdef`` gives a topic a
    different message definition under the same type name."""
    from rosbags.rosbag1 import Reader, Writer

    rename = rename or {}
    with Reader(src) as r, Writer(dst) as w:
        conns = {}
        for c in r.connections:
            if c.topic in drop:
                continue
            text = (msgdef or {}).get(c.topic)
            conns[c.id] = w.add_connection(rename.get(c.topic, c.topic), c.msgtype,
                                           msgdef=text or c.msgdef.data,
                                           md5sum="1" * 32 if text else c.digest)
        for c, t, raw in r.messages():
            if c.id in conns:
                w.write(conns[c.id], t, change(c.topic, bytes(raw)) if change else raw)
    return dst


def on(topic, fn):
    """A ``change`` that spoils the messages of one topic."""
    return lambda t, raw: fn(raw) if t == topic else raw


def with_msg(topic, fn):
    """A ``change`` that edits one topic's deserialised messages."""
    ts = typestore()
    types = {"/tf": "tf2_msgs/msg/TFMessage", "/tf_static": "tf2_msgs/msg/TFMessage"}

    def change(t, raw):
        if t != topic:
            return raw
        msg = ts.deserialize_ros1(raw, types[t])
        fn(msg)
        return ts.serialize_ros1(msg, types[t])
    return change


def zero_quaternion(msg):
    q = msg.transforms[0].transform.rotation
    q.x = q.y = q.z = q.w = 0.0


def nan_quaternion(msg):
    msg.transforms[0].transform.rotation.w = math.nan


def stamps(value_of):
    """A ``change`` that sets the colour frames' header stamps (bytes 4–12 in ROS 1)."""
    count = iter(range(1000))

    def change(t, raw):
        if t != "/camera/color/image_raw":
            return raw
        out = bytearray(raw)
        struct.pack_into("<iI", out, 4, *value_of(next(count)))
        return bytes(out)
    return change


COLOR, INFO = "/camera/color/image_raw", "/camera/color/camera_info"
DEPTH = "/camera/aligned_depth_to_color/image_raw"
BAD_BAGS = {
    "3-byte colour image": (dict(change=on(COLOR, lambda raw: raw[:3])),
                            "image_raw: field 'header'"),
    "truncated colour image": (dict(change=on(COLOR, lambda raw: raw[: len(raw) // 2])),
                               "image_raw: field 'message'"),
    "garbage CameraInfo": (dict(change=on(INFO, lambda raw: bytes(len(raw)))), "camera_info"),
    "short CameraInfo": (dict(change=on(INFO, lambda raw: raw[:40])),
                         "camera_info: field 'message'"),
    "garbage /tf": (dict(change=on("/tf", lambda raw: b"\xff" * len(raw))), "/tf"),
    "zero quaternion in /tf": (dict(change=with_msg("/tf", zero_quaternion)),
                               "/tf[0]: field 'rotation'"),
    "NaN quaternion in /tf_static": (dict(change=with_msg("/tf_static", nan_quaternion)),
                                     "/tf_static[0]: field 'rotation'"),
    "redefined Image": (dict(msgdef={COLOR: "std_msgs/Header header\nstring only_this",
                                     DEPTH: "std_msgs/Header header\nint8 only_that"}),
                        "'sensor_msgs/msg/Image' hash mismatch"),
}


@pytest.mark.parametrize("case", BAD_BAGS, ids=list(BAD_BAGS))
def test_a_bad_bag_is_one_line_naming_the_topic_and_field(case, good, tmp_path, capfd):
    kwargs, said = BAD_BAGS[case]
    bag = rewrite(good, tmp_path / "bad.bag", **kwargs)
    with pytest.raises(InputError) as err:
        read_bag(bag, world_frame="world")
    assert said in str(err.value) and "bad.bag" in str(err.value)
    capfd.readouterr()
    assert main(["capture", "import", str(bag), "--out", str(tmp_path / "o"),
                 "--world-frame", "world"]) == 2
    out = capfd.readouterr().err
    assert out.count("\n") == 1 and said in out, out
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_a_truncated_sqlite3_bag_is_one_line(tmp_path, mug, capfd):
    bag = write_bag(tmp_path / "r2", mug, layout="ros2-sqlite3", frames=3)
    db = next(bag.glob("*.db3"))
    db.write_bytes(db.read_bytes()[: db.stat().st_size // 2])
    assert main(["capture", "import", str(bag), "--out", str(tmp_path / "o")]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and "r2" in err and "readable ROS 1 / ROS 2 bag" in err, err


def test_realsense_fields_of_the_wrong_type_and_bad_extrinsics(tmp_path, mug):
    from rosbags.rosbag1 import Reader, Writer

    src = write_bag(tmp_path / "rs.bag", mug, layout="realsense", frames=1,
                    depth_frame="camera_depth_optical_frame", T_color_depth=np.eye(4))
    ts = typestore()
    units = "/device_0/sensor_0/option/Depth Units/value"
    dst = tmp_path / "units.bag"
    with Reader(src) as r, Writer(dst) as w:  # the depth unit as text
        conns = {c.id: w.add_connection(c.topic, "std_msgs/msg/String" if c.topic == units
                                        else c.msgtype, typestore=ts if c.topic == units
                                        else None,
                                        **({} if c.topic == units else
                                           {"msgdef": c.msgdef.data, "md5sum": c.digest}))
                 for c in r.connections}
        for c, t, raw in r.messages():
            body = ts.serialize_ros1(ts.types["std_msgs/msg/String"](data="0.001 m"),
                                     "std_msgs/msg/String") if c.topic == units else raw
            w.write(conns[c.id], t, body)
    with pytest.raises(InputError, match=r"Depth Units/value: field 'data'.*'0.001 m'"):
        read_bag(dst)
    extr = "/device_0/sensor_0/Depth_0/tf/0"

    def zero(t, raw):
        if t != extr:
            return raw
        m = ts.deserialize_ros1(raw, "geometry_msgs/msg/Transform")
        m.rotation.x = m.rotation.y = m.rotation.z = m.rotation.w = 0.0
        return ts.serialize_ros1(m, "geometry_msgs/msg/Transform")
    with pytest.raises(InputError, match=r"Depth_0/tf/0: field 'rotation'"):
        read_bag(rewrite(src, tmp_path / "extr.bag", zero))


@pytest.mark.parametrize("flag, value", [("--at", "nan"), ("--at", "inf"), ("--at", "1e300"),
                                         ("--at", "-1"), ("--max-dt", "inf"),
                                         ("--max-dt", "nan"), ("--max-dt", "0")])
def test_absurd_times_are_one_line(flag, value, good, tmp_path, capfd):
    assert main(["capture", "import", str(good), "--out", str(tmp_path / "o"),
                 flag, value]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and f"field '{flag}'" in err, err


@pytest.mark.parametrize("how", ["zero", "repeat"])
def test_stamps_that_are_zero_or_repeat_do_not_collapse_frames(how, good, tmp_path):
    value = (lambda i: (0, 0)) if how == "zero" else (lambda i: (1_700_000_000, 0))
    bag = rewrite(good, tmp_path / "s.bag", stamps(value))
    caps, notes = read_bag(bag, max_dt=0.02)
    assert len(caps) == 3 and len({c.capture_id for c in caps}) == 3
    assert any("zero or repeat" in n and "receive times" in n for n in notes)
    assert [round(c.origin["time_s"], 3) for c in caps] == [0.0, 0.033, 0.067]


def test_a_colour_camera_without_its_camera_info(good, tmp_path):
    # the depth is aligned to colour: its CameraInfo serves, with a note
    bag = rewrite(good, tmp_path / "aligned.bag", drop=(INFO,))
    caps, notes = read_bag(bag)
    assert len(caps) == 3 and any("no CameraInfo of its own" in n for n in notes)
    # the depth camera's own topics: its intrinsics are not the colour camera's
    bag = rewrite(good, tmp_path / "raw.bag", drop=(INFO,), rename={
        "/camera/aligned_depth_to_color/image_raw": "/camera/depth/image_raw",
        "/camera/aligned_depth_to_color/camera_info": "/camera/depth/camera_info"})
    with pytest.raises(InputError, match=r"field 'info topic'.*only the depth camera's"):
        read_bag(bag)


def test_the_frame_cache_survives_a_corrupt_stamp_and_refuses_a_file(good, tmp_path):
    cache = tmp_path / "frames"
    frames_cache([good], cache, every=1)
    stamp = cache / ".rec.imported.json"
    stamp.write_bytes(b"\xff{not json")
    frames_cache([good], cache, every=1)  # imported again, not a traceback
    assert json.loads(stamp.read_text())["every"] == 1
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match=r"file: expected a folder for the bags' frames"):
        frames_cache([good], tmp_path / "file", every=1)


def test_a_bag_and_a_ros2_folder_with_one_stem_are_refused(good, mug, tmp_path):
    folder = tmp_path / "bags"
    folder.mkdir()
    (folder / "rec.bag").write_bytes(good.read_bytes())
    write_bag(folder / "rec", mug, layout="ros2-sqlite3", frames=1)
    from gaafdex_core.capture.bag import bags_in

    with pytest.raises(InputError, match=r"same stem"):
        frames_cache(bags_in(folder), tmp_path / "cache", every=1)


@pytest.mark.parametrize("case", ["3-byte colour image", "zero quaternion in /tf"])
def test_the_review_app_on_a_bad_bag_is_one_line(case, good, tmp_path, capfd):
    from gaafdex_app.server import main as review

    kwargs, said = BAD_BAGS[case]
    bag = rewrite(good, tmp_path / "bad.bag", **kwargs)
    assert review(["--scenes", str(bag), "--out", str(tmp_path / "rev"), "--port", "0"]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and said in err, err
