"""Prediction on a chosen object: the crop, the heat mapped back and masked, the contact from
the object's depth only, the candidates scored, the tool fixing the gesture."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fakes import tabletop

from gaafdex_core.cli import main
from gaafdex_core.errors import InputError
from gaafdex_core.grasp import propose_grasp
from gaafdex_core.objects import (
    Target,
    crop_box,
    crop_image,
    find_objects,
    masked_heat,
    paste_map,
)
from gaafdex_core.predict import Predictor
from gaafdex_core.proposal import GraspProposal
from gaafdex_core.taxonomy import gesture_for


def test_crop_is_centred_on_the_box_with_the_margin_at_its_aspect() -> None:
    box = (100, 50, 200, 110)
    assert crop_box(box, aspect=1.0) == (85, 15, 215, 145)  # 100 wide → 130 square
    # 4 : 3 (the training images'): 100 × 60 → 131 × 98 (the width sets it), centred
    assert crop_box(box, aspect=4 / 3) == (84, 31, 215, 129)
    # a tall box: its height sets the crop, the width follows the aspect
    assert crop_box((0, 0, 30, 100), aspect=4 / 3) == (-72, -15, 101, 115)
    with pytest.raises(InputError, match="aspect"):
        crop_box(box, aspect=0.0)
    assert crop_box(box, margin=0.0) == (100, 30, 200, 130)  # no margin: the box's side
    for margin in (-0.1, float("nan")):
        with pytest.raises(InputError, match="margin"):
            crop_box(box, margin=margin)
    with pytest.raises(InputError, match="margin"):  # before any checkpoint is read
        Predictor(crop_margin=-0.5)
    rgb = np.zeros((60, 80, 3), np.uint8)
    rgb[:, :40] = 200
    c = crop_image(rgb, (-10, -10, 30, 30))  # reaches outside: filled with the median
    assert c.shape == (40, 40, 3)
    assert (c[15:, 15:] == 200).all() and (c[:10, :10] == np.median(rgb)).all()


def test_paste_map_puts_the_crop_back_where_it_came_from() -> None:
    crop = (20, 10, 60, 50)
    m = np.zeros((8, 8), np.float32)
    m[4, 4] = 1.0  # the crop's middle, at 8×8
    full = paste_map(m, crop, (100, 120))
    v, u = np.unravel_index(np.argmax(full), full.shape)
    assert abs(u - 42) <= 3 and abs(v - 32) <= 3
    assert full[:10].max() == 0 and full[:, :20].max() == 0
    # a crop reaching outside the image is clipped, not wrapped
    edge = paste_map(np.ones((4, 4), np.float32), (-20, -20, 20, 20), (100, 120))
    assert edge[:20, :20].min() > 0.9 and edge[20:].max() == 0


def test_masked_heat_keeps_the_object_and_renormalises() -> None:
    heat = np.linspace(0, 1, 100, dtype=np.float32).reshape(10, 10)
    mask = np.zeros((10, 10), bool)
    mask[2:4, 2:4] = True
    out = masked_heat(heat, mask)
    assert out.max() == pytest.approx(1.0) and (out[~mask] == 0).all()
    assert np.array_equal(masked_heat(np.zeros_like(heat), mask), np.zeros_like(heat))


def test_box_targets_are_checked() -> None:
    cap, _ = tabletop()
    t = Target.from_box([10, 20, 50, 60], cap)
    assert t.box == (10, 20, 50, 60) and t.mask is not None and t.mask.sum() == 40 * 40
    assert t.to_json() == {"id": None, "box": [10, 20, 50, 60]}
    for bad in ([10, 20, 5, 60], [0, 0, 999, 10], ["a", 1, 2, 3]):
        with pytest.raises(InputError, match="--box"):
            Target.from_box(bad, cap)


def test_contact_mask_keeps_the_contact_on_the_object() -> None:
    cap, masks = tabletop()
    # heat over the whole image, brightest on the table: the mask keeps it on the can
    yy, xx = np.mgrid[0:cap.height, 0:cap.width]
    heat = np.exp(-((xx - 40) ** 2 + (yy - 220) ** 2) / 2000.0).astype(np.float32)
    free = propose_grasp(cap, heat, "hold", gesture_id=6)
    on_can = propose_grasp(cap, heat, "hold", gesture_id=6, contact_mask=masks["can"])
    u, v = free.grasp.contact_pixel
    assert not masks["can"][v, u]
    u, v = on_can.grasp.contact_pixel
    assert masks["can"][v, u]
    with pytest.raises(InputError, match="contact_mask"):
        propose_grasp(cap, heat, "hold", gesture_id=6, contact_mask=np.ones((3, 3), bool))


def test_proposal_keeps_its_object_and_candidates(tmp_path: Path) -> None:
    cap, masks = tabletop()
    heat = masks["box"].astype(np.float32)
    p = propose_grasp(cap, heat, "hold", gesture_id=6)
    p.object = {"id": 1, "box": [1, 2, 30, 40], "score": 0.5}
    p.candidates = [{"id": 0, "box": [0, 0, 5, 5], "score": 0.1}, p.object]
    p.save(tmp_path / "p.json")
    back = GraspProposal.load(tmp_path / "p.json")
    assert back.object == p.object and back.candidates == p.candidates
    assert p.gesture_source == "given" and back.gesture_source == "given"
    old = {k: v for k, v in p.to_json().items() if k != "gesture_source"}
    assert GraspProposal.from_json(old).gesture_source is None  # written before it existed
    obj = json.loads((tmp_path / "p.json").read_text())
    for field, value in (("object", {"id": 1, "box": [5, 2, 3, 40]}),
                         ("object", {"id": -1, "box": [1, 2, 3, 4]}),
                         ("candidates", [{"id": 0, "box": [0, 0, 5, 5], "score": "high"}]),
                         ("gesture_source", "a guess"), ("gesture_source", 3)):
        bad = dict(obj, **{field: value})
        (tmp_path / "bad.json").write_text(json.dumps(bad))
        with pytest.raises(InputError, match=field):
            GraspProposal.load(tmp_path / "bad.json")


def test_predict_on_an_object_and_by_scoring_candidates(real_predictor) -> None:
    cap, masks = tabletop()
    scene = find_objects(cap)
    can = scene.at_pixel(*np.argwhere(masks["can"])[len(np.argwhere(masks["can"])) // 2][::-1])
    assert can is not None
    p, m = real_predictor.predict(cap, "hold", target=Target.of(can), tool="cup")
    u, v = p.grasp.contact_pixel
    assert can.mask[v, u]  # the contact is on the chosen object
    assert m["fine"].shape == (cap.height, cap.width) and m["fine"][~can.mask].max() == 0
    assert p.object == {"id": can.id, "box": list(can.box), "score": pytest.approx(
        float(m["task_score"]))}
    assert p.tool == "cup" and p.grasp.gesture_id == gesture_for("hold", "cup")
    # no object named: every candidate scored, the best chosen
    p2, _ = real_predictor.predict(cap, "hold", objects=scene)
    scores = {c["id"]: c["score"] for c in p2.candidates}
    assert sorted(scores) == [o.id for o in scene.objects]
    assert p2.object["id"] == max(scores, key=scores.get)
    u, v = p2.grasp.contact_pixel
    assert scene.get(p2.object["id"]).mask[v, u]
    with pytest.raises(InputError, match="tool"):
        real_predictor.predict(cap, "press", target=Target.of(can), tool="cup")


def test_predict_cli_object_box_and_tool(tmp_path: Path, capsys, backbone_weights) -> None:
    from gaafdex_core.capture import save_capture

    cap, _ = tabletop()
    folder = save_capture(cap, tmp_path / "table")
    assert main(["predict", str(folder), "--task", "hold", "--object", "0", "--tool", "cup",
                 "--json"]) == 0
    p = json.loads(capsys.readouterr().out)
    assert p["object"]["id"] == 0 and p["tool"] == "cup" and p["gesture_source"] == "tool: cup"
    assert main(["predict", str(folder), "--task", "hold", "--box", "150", "60", "210", "150",
                 "--json"]) == 0
    p = json.loads(capsys.readouterr().out)
    u, v = p["grasp"]["contact_pixel"]
    assert p["object"]["box"] == [150, 60, 210, 150] and 150 <= u < 210 and 60 <= v < 150
    # ours: with no tool, the gesture of the tool classifier's likeliest tool of the task
    assert main(["predict", str(folder), "--task", "hold", "--box", "150", "60", "210", "150",
                 "--gesture-from", "tool", "--json"]) == 0
    p = json.loads(capsys.readouterr().out)
    assert "gesture of the tool classifier's" in p["model"]
    assert p["gesture_source"].startswith("tool classifier: ")
    # the text line says where the gesture came from
    assert main(["predict", str(folder), "--task", "hold", "--box", "150", "60", "210", "150"]
                ) == 0
    assert ", the heads' p=0." in capsys.readouterr().out


@pytest.mark.parametrize("args, field", [
    (["--object", "9"], "object"), (["--tool", "cup"], "--tool"),
    (["--tool", "spaceship"], "--tool"), (["--box", "5", "5", "1", "1"], "--box")])
def test_predict_cli_bad_object_or_tool(tmp_path: Path, capfd, args, field) -> None:
    from gaafdex_core.capture import save_capture

    cap, _ = tabletop()
    folder = save_capture(cap, tmp_path / "table")
    code = main(["predict", str(folder), "--task", "press", *args])
    err = capfd.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and f"'{field}'" in err[0], err
