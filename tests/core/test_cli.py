import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from gaafdex_core.capture import save_capture
from gaafdex_core.cli import main
from gaafdex_core.hand import DEFAULT_URDF

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def scene(tmp_path, capture_factory):
    """A good capture folder (a cup-free plane) and a good heatmap beside it."""
    cap = capture_factory(width=160, height=120, depth=0.6, tool="drill", tasks=("press",))
    folder = save_capture(cap, tmp_path / "scene")
    yy, xx = np.mgrid[0:120, 0:160]
    heat = np.exp(-((xx - 80) ** 2 + (yy - 60) ** 2) / 50.0)
    cv2.imwrite(str(tmp_path / "heat.png"), np.round(heat * 255).astype(np.uint8))
    return folder, tmp_path / "heat.png"


def run(args, capsys):
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_propose_json(scene, capsys, tmp_path):
    folder, heat = scene
    code, out, err = run(["propose", folder, "--task", "press", "--heatmap", heat, "--json",
                          "--out", tmp_path / "p.json", "--render", tmp_path / "p.png"], capsys)
    assert code == 0 and err == ""
    proposal = json.loads(out)
    p = proposal["grasp"]
    assert p["gesture_id"] == 0 and p["functional_finger"] == "index"
    assert p["contact_pixel"] == [80, 60]
    assert p["contact_camera"][2] == pytest.approx(0.6)
    assert json.loads((tmp_path / "p.json").read_text()) == proposal
    assert cv2.imread(str(tmp_path / "p.png")).shape == (120, 160, 3)


def test_hand_and_gestures_commands(capsys, tmp_path):
    code, out, _ = run(["hand", "--gesture", "9", "--json"], capsys)
    info = json.loads(out)
    assert code == 0 and info["controller"]["index"] == round(1000 * (1.7 - 0.15) / 1.7)
    code, out, _ = run(["hand", "--from-controller", "1000", "1000", "1000", "1000", "1000",
                        "1000", "--json"], capsys)
    assert json.loads(out)["joints"]["R_thumb_proximal_yaw_joint"] == pytest.approx(-0.1)
    code, out, _ = run(["gestures", "--json"], capsys)
    assert [g["id"] for g in json.loads(out)] == list(range(14))
    code, out, _ = run(["gestures", "--render", tmp_path / "sheet.png"], capsys)
    sheet = cv2.imread(str(tmp_path / "sheet.png"))
    assert code == 0 and sheet.shape[0] > 500 and sheet.std() > 10  # not blank


# ---------------------------------------------------------------------------- bad input


def _camera(folder):
    return json.loads((folder / "camera.json").read_text())


def _write_camera(folder, meta):
    (folder / "camera.json").write_text(json.dumps(meta))


def bad_missing_fx(folder, heat, tmp):
    meta = _camera(folder)
    del meta["fx"]
    _write_camera(folder, meta)
    return ["propose", folder, "--task", "press", "--heatmap", heat], r"camera.json: field 'fx'"


def bad_non_numeric_fy(folder, heat, tmp):
    meta = _camera(folder)
    meta["fy"] = "abc"
    _write_camera(folder, meta)
    return ["capture", "info", folder], r"camera.json: field 'fy': expected a finite number"


def bad_sizes(folder, heat, tmp):
    cv2.imwrite(str(folder / "depth.png"), np.full((100, 150), 600, np.uint16))
    return ["capture", "info", folder], r"depth.png: field 'depth'.*160×120"


def bad_8bit_depth(folder, heat, tmp):
    cv2.imwrite(str(folder / "depth.png"), np.full((120, 160), 60, np.uint8))
    return ["capture", "info", folder], r"depth.png: field 'depth': expected a 16-bit"


def bad_nan_under_heat(folder, heat, tmp):
    depth = np.full((120, 160), 600, np.uint16)
    depth[40:80, 60:100] = 0  # no depth where the heat is
    cv2.imwrite(str(folder / "depth.png"), depth)
    mask = np.zeros((120, 160), np.uint8)
    mask[50:70, 70:90] = 255
    cv2.imwrite(str(heat), mask)
    return (["propose", folder, "--task", "press", "--heatmap", heat],
            r"field 'depth': expected valid depth under the heatmap")


def bad_empty_heatmap(folder, heat, tmp):
    cv2.imwrite(str(heat), np.zeros((120, 160), np.uint8))
    return (["propose", folder, "--task", "press", "--heatmap", heat],
            r"heat.png: field 'heatmap': expected some positive heat")


def bad_heatmap_size(folder, heat, tmp):
    cv2.imwrite(str(heat), np.full((60, 80), 200, np.uint8))
    return (["propose", folder, "--task", "press", "--heatmap", heat],
            r"heat.png: field 'heatmap': expected the capture's size 160×120")


def bad_task(folder, heat, tmp):
    return (["propose", folder, "--task", "poke", "--heatmap", heat],
            r"field '--task': expected one of hold, press")


def bad_gesture(folder, heat, tmp):
    return (["propose", folder, "--task", "press", "--heatmap", heat, "--gesture", "14"],
            r"field '--gesture': expected a gesture id 0…13, got '14'")


def bad_joint(folder, heat, tmp):
    return (["hand", "--joints", "R_index_proximal_joint=2.5"],
            r"field 'joint R_index_proximal_joint': expected a value within its limits")


def bad_urdf(folder, heat, tmp):
    text = DEFAULT_URDF.read_text()
    start = text.index('<joint name="R_thumb_proximal_pitch_joint"')
    end = text.index("</joint>", start) + len("</joint>")
    (tmp / "hand.urdf").write_text(text[:start] + text[end:])
    return (["propose", folder, "--task", "press", "--heatmap", heat, "--hand-urdf",
             tmp / "hand.urdf"], r"hand.urdf: field 'joint R_thumb_proximal_pitch_joint'")


def bad_truncated_png(folder, heat, tmp):
    data = (folder / "color.png").read_bytes()
    (folder / "color.png").write_bytes(data[: len(data) // 2])
    return ["capture", "info", folder], r"color.png: field 'color': expected a complete PNG"


def bad_json(folder, heat, tmp):
    (folder / "camera.json").write_text("{\"width\": 160,")
    return ["capture", "info", folder], r"camera.json: field 'camera.json': expected valid JSON"


def bad_tool(folder, heat, tmp):
    meta = _camera(folder)
    meta["tool"] = "chainsaw"
    _write_camera(folder, meta)
    return ["capture", "info", folder], r"camera.json: field 'tool': expected one of"


def bad_npz_without_k(folder, heat, tmp):
    np.savez(tmp / "x.npz", image=np.zeros((4, 4, 3), np.uint8), depth=np.ones((4, 4)))
    return (["capture", "import", tmp / "x.npz", "--out", tmp / "o"],
            r"x.npz: field 'intrinsics_matrix/K/intrinsics/camera_matrix'")


def bad_finger(folder, heat, tmp):
    return (["propose", folder, "--task", "press", "--heatmap", heat, "--finger", "toe"],
            r"field '--finger': expected one of thumb")


BAD = [bad_missing_fx, bad_non_numeric_fy, bad_sizes, bad_8bit_depth, bad_nan_under_heat,
       bad_empty_heatmap, bad_heatmap_size, bad_task, bad_gesture, bad_joint, bad_urdf,
       bad_truncated_png, bad_json, bad_tool, bad_npz_without_k, bad_finger]


@pytest.mark.parametrize("make_bad", BAD, ids=[f.__name__ for f in BAD])
def test_bad_input_gives_one_clear_line(scene, tmp_path, capsys, make_bad):
    folder, heat = scene
    args, pattern = make_bad(folder, heat, tmp_path)
    code, out, err = run(args, capsys)
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gaafdex: error: ")
    import re

    assert re.search(pattern, lines[0]), lines[0]


def test_bad_input_from_a_real_process_has_no_traceback(scene, tmp_path):
    folder, heat = scene
    args, _ = bad_truncated_png(folder, heat, tmp_path)
    proc = subprocess.run([sys.executable, "-m", "gaafdex_core.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "color.png" in proc.stderr


def test_bad_input_keeps_saved_files(scene, tmp_path, capsys):
    """A failed import writes nothing over an existing capture folder."""
    folder, _ = scene
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    np.savez(tmp_path / "x.npz", image=np.zeros((4, 4, 3), np.uint8), depth=np.ones((5, 4)),
             K=np.eye(3))
    code, _, _ = run(["capture", "import", tmp_path / "x.npz", "--out", folder], capsys)
    assert code == 2
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
