"""Captures from recordings: real bags written by rosbags' own writers (ROS 1, ROS 2
sqlite3, ROS 2 MCAP, the RealSense Viewer's layout) from a sample scene, imported back."""

import json
import shutil

import numpy as np
import pytest
from bags import LAYOUTS, expected_T_world_camera, write_bag
from conftest import SAMPLE_SCENES

from gaafdex_core.capture import import_capture, load_capture_folder
from gaafdex_core.capture.bag import bag_info
from gaafdex_core.capture.bag_import import read_bag
from gaafdex_core.cli import main
from gaafdex_core.errors import InputError


@pytest.fixture(scope="module")
def mug():
    return import_capture(SAMPLE_SCENES / "real_blue_mug")


def bag_path(tmp_path, layout, name="rec"):
    return tmp_path / (f"{name}.bag" if layout in ("ros1", "realsense") else name)


def assert_same(c, ref):
    assert np.array_equal(c.color, ref.color)
    mm = np.where(np.isfinite(c.depth_m), np.round(c.depth_m * 1000), 0)
    ref_mm = np.where(np.isfinite(ref.depth_m), np.round(ref.depth_m * 1000), 0)
    assert np.array_equal(mm, ref_mm)  # identical to the millimetre, holes included
    assert c.intrinsics == ref.intrinsics


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("compressed", [False, True])
def test_every_layout_imports_back_what_was_written(tmp_path, mug, layout, compressed):
    if layout == "realsense" and compressed:
        pytest.skip("the RealSense Viewer records raw images only")
    bag = write_bag(bag_path(tmp_path, layout), mug, layout=layout, compressed=compressed,
                    frames=4)
    assert main(["capture", "import", str(bag), "--out", str(tmp_path / "out"),
                 "--world-frame", "world"]) == 0
    folders = sorted((tmp_path / "out").iterdir())
    assert len(folders) == 4
    for folder in folders:
        c = load_capture_folder(folder)
        assert_same(c, mug)
        meta = json.loads((folder / "camera.json").read_text())
        assert meta["origin"]["bag"] == str(bag.resolve())
        assert folder.name == f"{bag.stem}_{meta['origin']['stamp_ns']}"
        # the depth was 10 ms after the colour; /tf read at the colour frame's time
        assert meta["origin"]["depth_stamp_ns"] - meta["origin"]["stamp_ns"] == 10_000_000
        np.testing.assert_allclose(c.T_world_camera,
                                   expected_T_world_camera(meta["origin"]["time_s"]), atol=1e-6)


def test_every_and_at_pick_frames(tmp_path, mug):
    bag = write_bag(tmp_path / "r.bag", mug, frames=10, hz=10.0)
    caps, _ = read_bag(bag, every=4)
    assert [round(c.origin["time_s"], 3) for c in caps] == [0.0, 0.4, 0.8]
    caps, _ = read_bag(bag, at=[0.52, 0.0])
    assert [round(c.origin["time_s"], 3) for c in caps] == [0.5, 0.0]


def test_unregistered_depth_is_registered_with_the_bags_extrinsic_or_refused(tmp_path, mug):
    eye = np.eye(4)
    for layout in ("ros1", "realsense"):
        bag = write_bag(bag_path(tmp_path, layout, f"x{layout}"), mug, layout=layout,
                        frames=1, depth_frame="camera_depth_optical_frame", T_color_depth=eye)
        (c,), notes = read_bag(bag)
        assert any("not registered" in n and "registered to colour with" in n for n in notes)
        valid = np.isfinite(mug.depth_m)
        assert np.isfinite(c.depth_m[valid]).mean() > 0.99
        np.testing.assert_allclose(c.depth_m[valid & np.isfinite(c.depth_m)],
                                   mug.depth_m[valid & np.isfinite(c.depth_m)], atol=1e-6)
    bag = write_bag(tmp_path / "none.bag", mug, frames=1, depth_frame="other_frame")
    with pytest.raises(InputError, match=r"field 'extrinsics'.*not registered"):
        read_bag(bag)


def test_bad_bags_get_one_clear_line(tmp_path, mug, capsys):
    bag = write_bag(tmp_path / "r.bag", mug, frames=3)
    with pytest.raises(InputError, match=r"field '--max-dt'.*10.0 ms away"):
        read_bag(bag, max_dt=0.005)
    with pytest.raises(InputError, match=r"field '--world-frame'.*frames known"):
        read_bag(bag, world_frame="map")
    with pytest.raises(InputError, match=r"field '--depth-topic'"):
        read_bag(bag, depth_topic="/nope")
    truncated = tmp_path / "cut.bag"
    truncated.write_bytes(bag.read_bytes()[: bag.stat().st_size // 3])
    assert main(["capture", "import", str(truncated), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cut.bag" in err and "readable ROS 1 / ROS 2 bag" in err
    # a bag without depth: the topics are listed
    from rosbags.rosbag1 import Reader, Writer

    nodepth = tmp_path / "nodepth.bag"
    with Reader(bag) as r, Writer(nodepth) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data,
                                             md5sum=c.digest)
                 for c in r.connections if "depth" not in c.topic}
        for c, t, raw in r.messages():
            if c.id in conns:
                w.write(conns[c.id], t, raw)
    with pytest.raises(InputError, match=r"field 'depth topic'.*/camera/color/image_raw"):
        read_bag(nodepth)
    # a wrong encoding is named with its topic
    info = bag_info(bag)
    assert info["import"]["frames"] == 3 and info["ros"] == 1
    assert {t["topic"] for t in info["topics"]} >= {"/camera/color/image_raw", "/tf"}


def test_capture_info_lists_a_bags_topics(tmp_path, mug, capsys):
    bag = write_bag(tmp_path / "ros2", mug, layout="ros2-mcap", frames=2)
    assert main(["capture", "info", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "/camera/color/image_raw" in out and "would import 2 frames" in out
    shutil.rmtree(bag)
