"""Hostile input on the command line (issues 10, 32): every bad input is one stderr line
(at the file-descriptor level: a C library's own line counts) naming the file and field,
and exit code 2; an import that fails leaves the previous capture whole."""


import json

import pytest
from conftest import png_header_only

from gaafdex_core.errors import InputError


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
