"""Hostile input (issue 10): what an operator's folder contains after months — records that
cannot be read, ids that would reach file paths, corrupt images, broken checkpoints — and
what any web page can send: nothing is lost, nothing is written outside the review folder,
nobody else drives the app, and each bad input is named in one clear line."""

import json
import math

import pyarrow.parquet as pq
import pytest
from fakes import FakePredictor

from gaafdex_app.predictions import PredictionCache
from gaafdex_app.scenes import scan_scenes
from gaafdex_app.session import UNDO_STEPS, ReviewSession
from gaafdex_core.capture import RGBDCapture
from gaafdex_core.errors import InputError
from gaafdex_core.records import ReviewStore, export


def broken_records(store: ReviewStore, good) -> dict[str, str]:
    """Beside ``good``: a truncated record, one of an unknown schema, one with an extra key."""
    text = json.dumps(good.to_json())
    files = {"trunc__press": text[: len(text) // 2],
             "future__press": json.dumps(dict(good.to_json(), schema_version=9)),
             "extra__press": json.dumps(dict(good.to_json(), surprise=1))}
    for rid, body in files.items():
        store.path(rid).write_text(body)
    return files


def test_unreadable_records_are_set_aside_never_deleted(tmp_path, record_factory):
    store = ReviewStore(tmp_path)
    good = store.save(record_factory("press", "accepted"), expected_revision=0)
    files = broken_records(store, good)
    assert store.statuses() == {good.record_id: "accepted"}  # the rest still lists
    assert set(store.unreadable) == set(files)
    assert "schema_version" in store.unreadable["future__press"]
    rows = pq.read_table(export(store)["parquet"])
    assert rows.column("record_id").to_pylist() == [good.record_id]
    moved = store.set_aside_unreadable()
    assert set(moved) == set(files)
    for rid, body in files.items():
        assert not store.path(rid).exists()
        kept = list(store.set_aside_dir.glob(f"{rid}.*.json"))
        assert len(kept) == 1 and kept[0].read_text() == body  # byte for byte
        assert kept[0].with_suffix(".reason.txt").read_text().strip() == moved[rid]


def test_a_session_sets_aside_the_record_it_cannot_read(sample_scene_copies, tmp_path):
    scenes = sample_scene_copies(["mouse_click"])
    store = ReviewStore(tmp_path / "rev")
    store.path("mouse_click__click").write_text('{"schema_version": 3, "grasp": [')
    s = ReviewSession(scan_scenes(scenes), store, PredictionCache(FakePredictor()))
    s.open_scene(0, "click")
    assert s.state is not None and s.status == "draft" and "set aside" in s.notices[0]
    assert s.accept().status == "accepted"  # and the record can be reviewed afresh
    assert len(list(store.set_aside_dir.glob("mouse_click__click.*.json"))) == 1


@pytest.mark.parametrize("capture_id", ["../../x", "a[1]", "with space", ".hidden", "x" * 200,
                                        "", "a/b"])
def test_capture_ids_that_would_reach_paths_are_refused(capture_id, sample_scene_copies,
                                                        capture_factory):
    scenes = sample_scene_copies(["mouse_click"])
    meta = json.loads((scenes / "mouse_click/camera.json").read_text())
    (scenes / "mouse_click/camera.json").write_text(json.dumps(dict(meta,
                                                                    capture_id=capture_id)))
    entry = scan_scenes(scenes)[0]
    if capture_id:  # "" falls back to the folder's name, which is safe
        assert entry.error and "capture_id" in entry.error
    cap = capture_factory()
    with pytest.raises(InputError, match="capture_id"):
        RGBDCapture(cap.color, cap.depth_m, cap.intrinsics, capture_id=capture_id or "/")


def test_importers_make_safe_ids(tmp_path):
    import numpy as np

    from gaafdex_core.capture import import_capture

    src = tmp_path / "my scan [1].npz"
    np.savez(src, image=np.zeros((4, 4, 3), np.uint8), depth=np.ones((4, 4), np.float32),
             K=np.array([[5.0, 0, 2], [0, 5.0, 2], [0, 0, 1]]))
    assert import_capture(src).capture_id == "my_scan__1_"


def bad_nan_pose(rec):
    rec["grasp"]["T_world_hand"][0][3] = math.nan


def bad_gesture(rec):
    rec["grasp"]["gesture_id"] = 99


def bad_joints(rec):
    rec["proposed"]["joints"] = {}


def bad_pixel(rec):
    rec["grasp"]["contact_pixel"] = "12, 40"


def bad_revision(rec):
    rec["revision"] = "3"


def bad_heatmap_path(rec):
    rec["heatmap_path"] = "/etc/passwd"


def bad_traversal_heatmap(rec):
    rec["heatmap_path"] = "heatmaps/../../../outside.png"


def bad_record_id(rec):
    rec["record_id"] = "../elsewhere__press"


def bad_seconds(rec):
    rec["seconds_spent"] = -1


@pytest.mark.parametrize("spoil, field", [
    (bad_nan_pose, "grasp.T_world_hand"), (bad_gesture, "grasp.gesture_id"),
    (bad_joints, "proposed.joint"), (bad_pixel, "grasp.contact_pixel"),
    (bad_revision, "revision"), (bad_heatmap_path, "heatmap_path"),
    (bad_traversal_heatmap, "heatmap_path"), (bad_record_id, "record_id"),
    (bad_seconds, "seconds_spent")], ids=lambda x: getattr(x, "__name__", x))
def test_record_fields_are_checked_when_read(spoil, field, tmp_path, record_factory):
    store = ReviewStore(tmp_path)
    rec = store.save(record_factory("press", "accepted"), expected_revision=0)
    obj = json.loads(json.dumps(rec.to_json()))
    spoil(obj)
    store.path(rec.record_id).write_text(json.dumps(obj, allow_nan=True))
    with pytest.raises(InputError, match=f"field '{field}"):
        store.load(rec.record_id)
    assert export(store)["parquet"].exists()  # the export goes on without it
    assert rec.record_id in store.unreadable


def test_undo_history_is_bounded(sample_scene_copies, tmp_path):
    s = ReviewSession(scan_scenes(sample_scene_copies(["mouse_click"])),
                      ReviewStore(tmp_path / "rev"), PredictionCache(FakePredictor()))
    s.open_scene(0, "click")
    for k in range(UNDO_STEPS + 20):
        s.set_joint("R_index_proximal_joint", 0.2 + 0.001 * k)
    undone = 0
    while s.undo():
        undone += 1
    assert undone == UNDO_STEPS


def png_header_only(width: int, height: int) -> bytes:
    """A tiny PNG file whose header claims ``width`` × ``height`` (a decompression bomb's)."""
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body)))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b""))
            + chunk(b"IEND", b""))


def test_a_decompression_bomb_is_refused_from_its_header(sample_scene_copies, tmp_path):
    import cv2
    import numpy as np

    from gaafdex_core.capture import load_capture_folder
    from gaafdex_core.io import header_size, image_size, read_color

    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(png_header_only(30_000, 30_000))
    assert bomb.stat().st_size < 100
    assert image_size(bomb) == (30_000, 30_000)  # from the header, nothing decoded
    with pytest.raises(InputError, match=r"bomb.png: field 'color': expected an image of at "
                       r"most 100,000,000 pixels.*30000×30000"):
        read_color(bomb)
    _, jpg = cv2.imencode(".jpg", np.zeros((37, 53, 3), np.uint8))
    assert header_size(jpg.tobytes()) == (53, 37)
    scene = sample_scene_copies(["mouse_click"]) / "mouse_click"
    (scene / "color.png").write_bytes(png_header_only(6_000, 4_000))  # under the limit
    with pytest.raises(InputError, match=r"color.png: field 'color': expected the capture's "
                       r"size 640×480 \(W×H\), got '6000×4000'"):
        load_capture_folder(scene)  # refused before decoding 24 million pixels


def test_concurrent_exports_and_a_reader_never_see_a_torn_file(tmp_path, record_factory):
    import threading

    store = ReviewStore(tmp_path)
    for task in ("press", "hold", "click"):
        store.save(record_factory(task, "accepted"), expected_revision=0)
    export(store)
    errors: list[BaseException] = []

    def exporter() -> None:
        try:
            for _ in range(15):
                export(ReviewStore(tmp_path))
        except BaseException as err:
            errors.append(err)

    def reader() -> None:
        try:
            for _ in range(60):
                assert pq.read_table(tmp_path / "export/corrections.parquet").num_rows == 3
        except BaseException as err:
            errors.append(err)

    threads = [threading.Thread(target=f) for f in (exporter, exporter, exporter, reader)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert not [p for p in (tmp_path / "export").rglob(".*") if p.is_file()]  # no temp left


def _handshake(url: str, origin: str | None, path: str = "") -> tuple[int | None, int]:
    """Connect to the app's websocket as a page of ``origin`` would (viser's protocol): the
    close code when the server closes it within 10 s (None: still open), and the bytes it
    sent meanwhile."""
    import asyncio

    import msgspec
    import viser
    import websockets

    received = 0

    async def run() -> int | None:
        nonlocal received
        proto = websockets.Subprotocol(f"viser-v{viser.__version__}")
        headers = {"Origin": origin} if origin else {}
        async with websockets.connect(url.replace("http://", "ws://") + path,
                                      subprotocols=[proto],
                                      additional_headers=headers, max_size=None) as ws:
            await ws.send(msgspec.msgpack.encode({
                "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0),
                "position": (0.0, 0.0, 1.0), "fov": 1.0, "near": 0.01, "far": 100.0,
                "image_height": 800, "image_width": 1280, "look_at": (0.0, 0.0, 0.0),
                "up_direction": (0.0, 0.0, 1.0)}))
            try:
                async with asyncio.timeout(10):
                    while True:
                        received += len(await ws.recv())
            except TimeoutError:
                return None
            except websockets.ConnectionClosed as closed:
                return closed.rcvd.code if closed.rcvd else -1

    return asyncio.run(run()), received


def test_a_page_of_another_origin_is_refused(sample_scene_copies, tmp_path):
    import socket

    from gaafdex_app.server import ReviewApp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = ReviewApp(sample_scene_copies(["mouse_click"]), out=tmp_path / "rev", port=port,
                    prefetch=False, verbose=False, predictor=FakePredictor(),
                    allow_origins=["http://tools.lab.example:9000"])
    try:
        code, foreign = _handshake(app.url, "http://evil.example")
        assert code == 1008 and app.views == {}
        code, own = _handshake(app.url, f"http://localhost:{port}")  # its own page
        assert code is None and own > 100_000 > 20 * foreign  # it got the panel and the scene
        code, allowed = _handshake(app.url, "http://tools.lab.example:9000")
        assert code is None and allowed > 100_000
    finally:
        app.stop()


def _capture(tmp_path):
    """A small capture folder and a heatmap PNG for the command-line cases."""
    import cv2
    import numpy as np
    from conftest import make_capture

    from gaafdex_core.capture import save_capture

    folder = save_capture(make_capture(160, 120, depth=0.6, tool="drill"), tmp_path / "cap")
    heat = np.zeros((120, 160), np.uint8)
    heat[55:65, 75:85] = 255
    cv2.imwrite(str(tmp_path / "heat.png"), heat)
    return folder, tmp_path / "heat.png"


def _set_camera(folder, text: str) -> None:
    (folder / "camera.json").write_text(text)


def case_top_n_zero(folder, heat, tmp):
    return ["propose", folder, "--task", "press", "--heatmap", heat, "--top-n", "0"], "--top-n"


def case_device_toaster(folder, heat, tmp):
    return ["predict", folder, "--task", "press", "--device", "toaster"], "--device"


def case_camera_json_a_folder(folder, heat, tmp):
    (folder / "camera.json").unlink()
    (folder / "camera.json").mkdir()
    return ["capture", "info", folder], "camera.json"


def case_camera_json_nested_deep(folder, heat, tmp):
    _set_camera(folder, "[" * 100_000 + "]" * 100_000)
    return ["capture", "info", folder], "nested"


def case_a_400_digit_integer(folder, heat, tmp):
    meta = json.loads((folder / "camera.json").read_text())
    _set_camera(folder, json.dumps(meta).replace('"fx": 60.0', '"fx": ' + "9" * 400))
    return ["capture", "info", folder], "field 'fx'"


def case_a_tiny_focal_length(folder, heat, tmp):
    meta = json.loads((folder / "camera.json").read_text())
    _set_camera(folder, json.dumps(dict(meta, fx=1e-300)))
    return ["capture", "info", folder], "field 'fx': expected a focal length"


def case_render_to_gif(folder, heat, tmp):
    return (["propose", folder, "--task", "press", "--heatmap", heat, "--render",
             tmp / "x.gif"], "x.gif")


def case_out_is_a_folder(folder, heat, tmp):
    (tmp / "a_folder").mkdir()
    return (["propose", folder, "--task", "press", "--heatmap", heat, "--out",
             tmp / "a_folder"], "a_folder")


def case_out_in_a_read_only_folder(folder, heat, tmp):
    import os

    ro = tmp / "ro"
    ro.mkdir()
    os.chmod(ro, 0o555)
    if os.access(ro, os.W_OK):  # root writes anywhere: make the target's folder a file
        (tmp / "file").write_text("x")
        return (["propose", folder, "--task", "press", "--heatmap", heat, "--out",
                 tmp / "file" / "p.json"], "file")
    return (["propose", folder, "--task", "press", "--heatmap", heat, "--out",
             ro / "p.json"], "ro")


def test_the_review_command_refuses_a_port_out_of_range(capsys):
    from gaafdex_app.server import main

    with pytest.raises(SystemExit) as stop:
        main(["--port", "70000"])
    err = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2 and len(err) == 1 and "70000" in err[0]


def case_realsense_without_depth(folder, heat, tmp):
    src = tmp / "rs"
    (src / "color").mkdir(parents=True)
    (src / "camera_intrinsic.json").write_text(json.dumps(
        {"width": 4, "height": 4, "intrinsic_matrix": [5, 0, 0, 0, 5, 0, 2, 2, 1]}))
    return ["capture", "import", src, "--out", tmp / "o"], "depth/"


def case_tum_line_without_a_file(folder, heat, tmp):
    src = tmp / "tum"
    src.mkdir()
    (src / "rgb.txt").write_text("1.0\n")
    (src / "depth.txt").write_text("1.0 depth/1.png\n")
    return ["capture", "import", src, "--out", tmp / "o"], "rgb.txt: field 'line 1'"


def case_tum_not_utf8(folder, heat, tmp):
    src = tmp / "tum"
    src.mkdir()
    (src / "rgb.txt").write_bytes(b"\xff\xfe\x00garbage")
    (src / "depth.txt").write_text("1.0 depth/1.png\n")
    return ["capture", "import", src, "--out", tmp / "o"], "rgb.txt"


def case_graspnet_meta_as_text(folder, heat, tmp):
    (folder / "meta.mat").write_text("not a mat file")
    (folder / "camera.json").unlink()
    return ["capture", "import", folder, "--out", tmp / "o"], "meta.mat"


def case_npz_corrupt_zip(folder, heat, tmp):
    (tmp / "x.npz").write_bytes(b"PK\x03\x04 broken")
    return ["capture", "import", tmp / "x.npz", "--out", tmp / "o"], "x.npz"


def case_npz_0d_depth(folder, heat, tmp):
    import numpy as np

    np.savez(tmp / "x.npz", image=np.zeros((4, 4, 3), np.uint8), depth=np.float32(1.0),
             K=np.array([[5.0, 0, 2], [0, 5.0, 2], [0, 0, 1]]))
    return ["capture", "import", tmp / "x.npz", "--out", tmp / "o"], "field 'depth'"


def case_npz_colours_over_255(folder, heat, tmp):
    import numpy as np

    np.savez(tmp / "x.npz", image=np.full((4, 4, 3), 300.0), depth=np.ones((4, 4), np.float32),
             K=np.array([[5.0, 0, 2], [0, 5.0, 2], [0, 0, 1]]))
    return ["capture", "import", tmp / "x.npz", "--out", tmp / "o"], "field 'image'"


def _checkpoint_with(tmp, **changes):
    from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT

    meta = json.loads(DEMO_CHECKPOINT.with_suffix(".json").read_text())
    for key, value in changes.items():
        if key == "width":
            meta["heads"]["width"] = value
        else:
            meta[key] = value
    (tmp / "ck.json").write_text(json.dumps(meta))
    (tmp / "ck.safetensors").write_bytes(DEMO_CHECKPOINT.with_suffix(".safetensors")
                                         .read_bytes())
    return tmp / "ck"


def case_checkpoint_image_size_text(folder, heat, tmp):
    return (["predict", folder, "--task", "press", "--checkpoint",
             _checkpoint_with(tmp, image_size="abc")], "field 'image_size'")


def case_checkpoint_image_size_huge(folder, heat, tmp):
    return (["predict", folder, "--task", "press", "--checkpoint",
             _checkpoint_with(tmp, image_size=20000)], "field 'image_size'")


def case_checkpoint_heads_too_wide(folder, heat, tmp):
    return (["predict", folder, "--task", "press", "--checkpoint",
             _checkpoint_with(tmp, width=200000)], "field 'heads.width'")


def case_backbone_weights_not_onnx(folder, heat, tmp):
    (tmp / "w.onnx").write_bytes(b"\x00\x01 not onnx at all" * 10)
    return (["predict", folder, "--task", "press", "--backbone-weights", tmp / "w.onnx"],
            "w.onnx")



def case_checkpoint_image_size_zero(folder, heat, tmp):
    return (["predict", folder, "--task", "press", "--checkpoint",
             _checkpoint_with(tmp, image_size=0)], "field 'image_size'")


def case_checkpoint_nan_weights(folder, heat, tmp):
    """Was: a proposal from NaN maps, or an error blaming the capture's camera.json."""
    import numpy as np
    from safetensors.numpy import load_file, save_file

    stem = _checkpoint_with(tmp)
    tensors = load_file(str(stem.with_suffix(".safetensors")))
    name = sorted(tensors)[0]
    tensors[name] = np.full_like(tensors[name], np.nan)
    save_file(tensors, str(stem.with_suffix(".safetensors")))
    return (["predict", folder, "--task", "press", "--checkpoint", stem],
            f"ck.safetensors: field '{name}': expected finite weights")


def case_npz_object_arrays(folder, heat, tmp):
    import numpy as np

    np.savez(tmp / "x.npz", image=np.array([object(), 1], dtype=object),
             depth=np.ones((4, 4), np.float32), K=np.eye(3))
    return ["capture", "import", tmp / "x.npz", "--out", tmp / "o"], "allow_pickle=False"


def case_corrupt_jpeg_with_its_end_marker(folder, heat, tmp):
    """Was: decoded into garbage by OpenCV, with a libjpeg line on stderr."""
    import cv2
    import numpy as np

    image = (np.random.default_rng(0).random((120, 160, 3)) * 255).astype(np.uint8)
    data = bytearray(cv2.imencode(".jpg", image)[1].tobytes())
    data[1000:3000] = bytes(2000)  # zeros inside the entropy-coded data; FF D9 kept
    (folder / "color.png").unlink()
    (folder / "color.jpg").write_bytes(bytes(data))
    return ["capture", "info", folder], "color.jpg: field 'color': expected a JPEG that decodes"


def case_png_with_corrupt_data(folder, heat, tmp):
    """Was: a "libpng error" line on stderr before ours."""
    data = bytearray((folder / "depth.png").read_bytes())
    data[data.find(b"IDAT") + 20] ^= 0xFF
    (folder / "depth.png").write_bytes(bytes(data))
    return ["capture", "info", folder], "depth.png: field 'depth': expected a PNG that decodes"


def case_image_over_opencvs_pixel_limit(folder, heat, tmp):
    """An image over OpenCV's 2^30-pixel limit, with our own limit raised above it."""
    meta = json.loads((folder / "camera.json").read_text())
    _set_camera(folder, json.dumps(dict(meta, width=40_000, height=30_000, cx=20_000.0,
                                        cy=15_000.0)))
    (folder / "color.png").write_bytes(png_header_only(40_000, 30_000))
    return (["capture", "info", folder], "color.png: field 'color': expected a PNG that decodes",
            lambda mp: mp.setenv("GAAFDEX_MAX_IMAGE_PIXELS", "2000000000"))


def case_urdf_not_well_formed(folder, heat, tmp):
    """Was: two lines from yourdfpy's lxml parse, then an error saying joints were missing."""
    (tmp / "bad.urdf").write_text("<robot name='x'><link name='a'></robot")
    return ["hand", "--gesture", "0", "--urdf", tmp / "bad.urdf"], "expected well-formed XML"


def case_no_depth_under_the_heat(folder, heat, tmp):
    """Was: blamed on camera.json; the depth file is named."""
    import cv2

    depth = cv2.imread(str(folder / "depth.png"), cv2.IMREAD_UNCHANGED)
    depth[50:70, 70:90] = 0  # a hole under the heat
    cv2.imwrite(str(folder / "depth.png"), depth)
    return (["propose", folder, "--task", "press", "--heatmap", heat],
            "cap/depth.png: field 'depth': expected valid depth")


def case_disk_full_on_output(folder, heat, tmp):
    import errno

    def full(path, data):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    return (["propose", folder, "--task", "press", "--heatmap", heat, "--out", tmp / "p.json"],
            "No space left on device",
            lambda mp: mp.setattr("gaafdex_core.io.atomic_write_bytes", full))



def _npz(tmp, **arrays):
    import numpy as np

    base = {"image": np.zeros((4, 4, 3), np.uint8), "depth": np.ones((4, 4), np.float32),
            "K": np.array([[5.0, 0, 2], [0, 5.0, 2], [0, 0, 1]])}
    np.savez(tmp / "x.npz", **dict(base, **arrays))
    return ["capture", "import", tmp / "x.npz", "--out", tmp / "o"]


def case_npz_complex_depth(folder, heat, tmp):
    """Was: numpy's ComplexWarning (two stderr lines), and the import went on."""
    import numpy as np

    return _npz(tmp, depth=np.ones((4, 4), np.complex128)), "field 'depth': expected an array of"


def case_npz_depth_beyond_float32(folder, heat, tmp):
    """Was: numpy's "overflow encountered in cast" on stderr; such depth is simply invalid."""
    import numpy as np

    return _npz(tmp, depth=np.full((4, 4), 1e300)), "field 'depth': expected some valid depth"


def case_npz_camera_matrix_of_strings(folder, heat, tmp):
    """Was: a ValueError traceback."""
    import numpy as np

    return _npz(tmp, K=np.full((3, 3), "a")), "field 'K': expected an array of real numbers"


def case_npz_nan_colours(folder, heat, tmp):
    """Was: NaN colours written as black."""
    import numpy as np

    return _npz(tmp, image=np.full((4, 4, 3), np.nan)), "field 'image': expected finite colour"


CLI_CASES = [case_top_n_zero, case_device_toaster, case_camera_json_a_folder,
             case_camera_json_nested_deep, case_a_400_digit_integer, case_a_tiny_focal_length,
             case_render_to_gif, case_out_is_a_folder, case_out_in_a_read_only_folder,
             case_realsense_without_depth, case_tum_line_without_a_file, case_tum_not_utf8,
             case_graspnet_meta_as_text, case_npz_corrupt_zip, case_npz_0d_depth,
             case_npz_colours_over_255, case_checkpoint_image_size_text,
             case_checkpoint_image_size_huge, case_checkpoint_heads_too_wide,
             case_backbone_weights_not_onnx, case_checkpoint_image_size_zero,
             case_checkpoint_nan_weights, case_npz_object_arrays,
             case_corrupt_jpeg_with_its_end_marker, case_png_with_corrupt_data,
             case_image_over_opencvs_pixel_limit, case_urdf_not_well_formed,
             case_no_depth_under_the_heat, case_disk_full_on_output, case_npz_complex_depth,
             case_npz_depth_beyond_float32, case_npz_camera_matrix_of_strings,
             case_npz_nan_colours]


@pytest.mark.parametrize("case", CLI_CASES, ids=lambda c: c.__name__[5:])
def test_bad_input_is_one_line_and_exit_2(case, tmp_path, capfd, monkeypatch):
    """One stderr line at the file-descriptor level too (a C library's own line counts)."""
    from gaafdex_core.cli import main

    folder, heat = _capture(tmp_path)
    args, needle, *setup = case(folder, heat, tmp_path)
    for apply in setup:
        apply(monkeypatch)
    try:
        code = main([str(a) for a in args])
    except SystemExit as stop:  # argparse's usage errors
        code = stop.code
    err = capfd.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert needle in err[0] and err[0].startswith("gaafdex"), err[0]


def test_an_import_swaps_the_whole_folder_in_when_complete(tmp_path, capture_factory,
                                                          monkeypatch):
    import cv2
    import numpy as np

    from gaafdex_core import io
    from gaafdex_core.capture import load_capture_folder, save_capture

    old = capture_factory(capture_id="cap", seed=1)
    folder = save_capture(old, tmp_path / "cap")
    (folder / "gt_press.png").write_bytes(b"a file of the previous capture")
    new = capture_factory(capture_id="cap", seed=2, depth=0.8)
    real = io.atomic_write_bytes
    calls = []

    def dies_on_the_depth(path, data):
        calls.append(path)
        if len(calls) == 2:  # after the colour image, before the depth and camera.json
            raise OSError(28, "No space left on device", str(path))
        return real(path, data)

    monkeypatch.setattr("gaafdex_core.io.atomic_write_bytes", dies_on_the_depth)
    with pytest.raises(OSError, match="No space left"):
        save_capture(new, tmp_path / "cap")
    monkeypatch.undo()
    kept = load_capture_folder(folder)  # the previous capture, whole
    assert np.array_equal(kept.color, old.color) and np.allclose(kept.depth_m, 0.5)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cap"]  # no half-written folder
    save_capture(new, tmp_path / "cap")
    assert not (folder / "gt_press.png").exists()  # nothing stale of the previous one
    assert np.array_equal(cv2.imread(str(folder / "color.png"))[:, :, ::-1], new.color)


def test_with_a_token_only_the_printed_url_connects(sample_scene_copies, tmp_path):
    from urllib.parse import parse_qs, urlsplit

    from gaafdex_app.server import ReviewApp

    app = ReviewApp(sample_scene_copies(["mouse_click"]), out=tmp_path / "rev", port=0,
                    prefetch=False, verbose=False, predictor=FakePredictor(),
                    token="s3cret-t0ken")
    try:
        base = f"http://127.0.0.1:{app.server.get_port()}"
        ws = parse_qs(urlsplit(app.url).query)["websocket"][0]
        assert ws == base.replace("http", "ws") + "/?token=s3cret-t0ken"
        assert _handshake(base, None)[0] == 1008
        assert _handshake(base, None, "/?token=guess")[0] == 1008
        code, sent = _handshake(base, None, "/?token=s3cret-t0ken")
        assert code is None and sent > 100_000
    finally:
        app.stop()


def test_off_loopback_the_token_is_on_by_default(monkeypatch, sample_scene_copies, capsys):
    import gaafdex_app.server as server

    made = {}

    class StopError(Exception):
        pass

    def fake_app(*args, **kwargs):  # no server on a non-loopback address in a test
        made.update(kwargs)
        raise StopError

    monkeypatch.setattr(server, "ReviewApp", fake_app)
    scenes = sample_scene_copies(["mouse_click"])
    with pytest.raises(StopError):
        server.main(["--scenes", str(scenes), "--host", "0.0.0.0", "--allow-remote"])
    assert made["token"] and len(made["token"]) >= 16
    with pytest.raises(StopError):
        server.main(["--scenes", str(scenes)])
    assert made["token"] is None
    with pytest.raises(StopError):
        server.main(["--scenes", str(scenes), "--token", "mine"])
    assert made["token"] == "mine"


def test_nothing_is_written_outside_the_review_folder(sample_scene_copies, tmp_path,
                                                      record_factory):
    scenes = sample_scene_copies(["mouse_click", "drill_press_hold"])
    out = tmp_path / "deep" / "rev"
    store = ReviewStore(out)
    good = record_factory("press", "accepted")
    hostile = []
    for change in ({"capture_id": "../../escape", "record_id": "../../escape__press"},
                   {"heatmap_path": "/etc/passwd", "status": "accepted"},
                   {"heatmap_path": "heatmaps/../../../../outside.png"},
                   {"record_id": "x__press", "capture_id": "x/../../y"}):
        obj = dict(good.to_json(), **change)
        name = f"hostile{len(hostile)}__press"
        store.path(name).write_text(json.dumps(obj))
        hostile.append(name)

    def outside() -> set:
        return {p for p in tmp_path.rglob("*") if out not in p.parents and p != out}

    before = {p: p.stat().st_mtime_ns for p in outside() if p.is_file()}
    s = ReviewSession(scan_scenes(scenes), ReviewStore(out), PredictionCache(FakePredictor()))
    assert s.next_unreviewed() is not None
    s.accept()
    s.next_unreviewed()
    s.skip()
    export(ReviewStore(out))
    assert {p: p.stat().st_mtime_ns for p in outside() if p.is_file()} == before
    fresh = ReviewStore(out)
    fresh.statuses()
    assert set(hostile) <= set(fresh.unreadable)


def test_an_all_zero_gt_heatmap_is_refused_not_scored_as_zero(tmp_path):
    import cv2
    import numpy as np

    from gaafdex_core.data.fah import FAHImage, read_gt

    gt = tmp_path / "GT" / "press" / "drill" / "drill_000000.png"
    gt.parent.mkdir(parents=True)
    cv2.imwrite(str(gt), np.zeros((8, 8), np.uint8))
    image = FAHImage(tmp_path / "drill_000000.jpg", "press", "drill", gt_path=gt)
    with pytest.raises(InputError, match=r"drill_000000.png: field 'GT': expected a GT heatmap "
                       "with some positive heat"):
        read_gt(image)


def test_a_capture_too_large_to_decode_does_not_stop_the_app(sample_scene_copies, tmp_path):
    """The scan reads camera.json only; the bomb is refused from its header when opened, and
    listed with the reason, while the other scenes are reviewed."""
    from gaafdex_app.server import ReviewApp

    scenes = sample_scene_copies(["mouse_click", "cup_hold"])
    (scenes / "cup_hold" / "color.png").write_bytes(png_header_only(30_000, 30_000))
    app = ReviewApp(scenes, out=tmp_path / "rev", port=0, prefetch=True, verbose=False,
                    predictor=FakePredictor())
    try:
        assert app.url.startswith("http://127.0.0.1:")
        bomb = next(e for e in app.scenes if e.folder.name == "cup_hold")
        for _ in range(2):  # the first read (this call's or the prefetch's), then the cache's
            with pytest.raises(InputError, match="at most 100,000,000 pixels"):
                app.captures.get(bomb)
        assert "30000×30000" in app.captures.error(bomb)
        good = next(e for e in app.scenes if e.folder.name == "mouse_click")
        assert app.captures.get(good).width == 640
    finally:
        app.stop()
