"""Real images annotated by looking (issue 33): the project's annotation file covers the
tools of real_adapt and reads, a malformed one is one clear line, the dense GT sits on the
region, sources can be held out, and the real validation scores the model."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from gaafdex_core.cli import main
from gaafdex_core.data.real import (
    cases,
    dense_gt,
    leave_one_source_out,
    load_real_annotations,
    region_mask,
)
from gaafdex_core.errors import InputError

ANNOTATIONS = Path(__file__).parents[3] / "data" / "real" / "annotations.json"
#: the project tools that appear in real_adapt (issue 33's list, and the mouse)
COVERED = {"drill", "bottle", "cup", "scissors", "knife", "hammer", "screwdriver",
           "spraybottle", "flashlight", "mouse", "kettle"}


def test_the_annotations_read_and_cover_the_tools_of_real_adapt():
    images = load_real_annotations(ANNOTATIONS)
    assert {obj.tool for im in images for obj in im.objects} == COVERED
    assert {im.source for im in images} == {"ycbv", "umd", "umd_ood", "gqcnn", "ego", "hope",
                                            "lmo", "iit", "epic", "doh"}
    # GQ-CNN's three clutter and three single-object scenes (.npy), the LM-O frame (.png)
    assert sum(im.depth is not None for im in images) == 7
    for im, obj, task in cases(images):
        for u0, v0, u1, v1 in obj.regions[task]:  # each region on (or at) its tool
            a0, b0, a1, b1 = obj.box
            assert a0 - 3 <= u0 < u1 <= a1 + 3 and b0 - 3 <= v0 < v1 <= b1 + 3, (im.id, task)


def test_every_annotated_image_is_in_the_shared_folder_at_its_size(shared):
    images = load_real_annotations(ANNOTATIONS, shared)
    assert len(images) >= 32


def good_doc() -> dict:
    return {"schema_version": 1, "images": [{
        "id": "x", "file": "real_adapt/x.png", "source": "s", "size": [64, 48],
        "provenance": "made up",
        "objects": [{"tool": "drill", "box": [10, 10, 50, 40],
                     "regions": {"press": [[20, 15, 25, 20]], "hold": [[20, 20, 30, 38]]}}]}]}


def spoil(doc: dict, change) -> dict:
    change(doc)
    return doc


BAD = {
    "schema": (lambda d: d.update(schema_version=2), "field 'schema_version'"),
    "unknown tool": (lambda d: d["images"][0]["objects"][0].update(tool="wrench"),
                     "field 'images[0].objects[0].tool'"),
    "a task missing": (lambda d: d["images"][0]["objects"][0]["regions"].pop("press"),
                       "field 'images[0].objects[0].regions'"),
    "a task it does not pair with": (
        lambda d: d["images"][0]["objects"][0]["regions"].update(open=[[1, 1, 2, 2]]),
        "one entry for each task FAH pairs with drill"),
    "box outside": (lambda d: d["images"][0]["objects"][0].update(box=[10, 10, 80, 40]),
                    "field 'images[0].objects[0].box'"),
    "region as text": (lambda d: d["images"][0]["objects"][0]["regions"].update(
        hold=[["20", 20, 30, 38]]), "field 'images[0].objects[0].regions.hold[0]'"),
    "outside the shared folder": (lambda d: d["images"][0].update(file="../../etc/passwd"),
                                  "field 'images[0].file'"),
    "duplicate id": (lambda d: d["images"].append(json.loads(json.dumps(d["images"][0]))),
                     "field 'images[1].id'"),
    "an unknown key": (lambda d: d["images"][0].update(colour="red"), "images[0].colour"),
    "depth not a .npy": (lambda d: d["images"][0].update(
        depth={"file": "real_adapt/d.pkl", "intrinsics": [500, 500, 32, 24]}),
        "field 'images[0].depth.file'"),
    "intrinsics as text": (lambda d: d["images"][0].update(
        depth={"file": "real_adapt/d.npy", "intrinsics": ["500", 500, 32, 24]}),
        "field 'images[0].depth.intrinsics'"),
    "a depth PNG without its scale": (lambda d: d["images"][0].update(
        depth={"file": "real_adapt/d.png", "intrinsics": [500, 500, 32, 24]}),
        "field 'images[0].depth.depth_scale'"),
    "a scale for metres": (lambda d: d["images"][0].update(
        depth={"file": "real_adapt/d.npy", "intrinsics": [500, 500, 32, 24],
               "depth_scale": 1000}), "field 'images[0].depth.depth_scale'"),
    "a scale of zero": (lambda d: d["images"][0].update(
        depth={"file": "real_adapt/d.png", "intrinsics": [500, 500, 32, 24],
               "depth_scale": 0}), "field 'images[0].depth.depth_scale'"),
}


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_a_malformed_file_is_one_line(case, tmp_path, capfd):
    change, said = BAD[case]
    path = tmp_path / "ann.json"
    path.write_text(json.dumps(spoil(good_doc(), change)))
    with pytest.raises(InputError, match=r"ann\.json"):
        load_real_annotations(path)
    assert main(["real", "check", str(path)]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and said in err, err


def test_an_image_with_depth_is_a_capture_with_its_depth(shared, tmp_path):
    from gaafdex_core.evaluate_real import image_capture, read_depth_npy

    images = {im.id: im for im in load_real_annotations(ANNOTATIONS, shared)}
    cap = image_capture(images["gqcnn_clutter_0"], shared)
    assert cap.intrinsics.fx == 525.0 and 0.5 < np.nanmedian(cap.depth_m) < 0.9
    assert np.isnan(image_capture(images["ycbv_000002"], shared).depth_m).all()
    lmo = image_capture(images["lmo_000000"], shared)  # a 16-bit PNG of millimetres
    raw = cv2.imread(str(shared / "real_adapt/sam6d_lmo_example/depth.png"), -1)
    assert lmo.intrinsics.fx == pytest.approx(572.4114)
    np.testing.assert_allclose(lmo.depth_m[raw > 0], raw[raw > 0] / 1000.0, rtol=1e-6)
    assert np.isnan(lmo.depth_m[raw == 0]).all() and (raw == 0).any()
    bad = tmp_path / "d.npy"
    np.save(bad, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(InputError, match=r"d\.npy: field 'depth'"):  # never unpickled
        read_depth_npy(bad, (480, 640))
    np.save(bad, np.zeros((10, 10), np.float32))
    with pytest.raises(InputError, match="640×480"):
        read_depth_npy(bad, (480, 640))


def test_dense_gt_is_a_blob_over_the_region():
    region = [(20, 10, 40, 30)]
    gt = dense_gt(region, (64, 48))
    assert gt.shape == (48, 64) and gt.max() == pytest.approx(1.0)
    v, u = np.unravel_index(int(np.argmax(gt)), gt.shape)
    assert 20 <= u < 40 and 10 <= v < 30
    inside = region_mask([(15, 5, 45, 35)], (64, 48))
    assert gt[inside].sum() > 0.8 * gt.sum()  # the mass on the region (a margin of 5 px)
    assert gt[0, 63] < 1e-3


def test_leave_one_source_out_holds_each_source_out():
    images = load_real_annotations(ANNOTATIONS)
    splits = leave_one_source_out(images)
    assert set(splits) == {im.source for im in images}
    for source, (train, held) in splits.items():
        assert held and all(im.source == source for im in held)
        assert all(im.source != source for im in train)
        assert len(train) + len(held) == len(images)


def test_an_images_instances_of_one_tool_are_one_choice_but_each_a_box_case():
    from gaafdex_core.evaluate_real import summarise

    def row(image, obj, task, box_hit, named_ok, recall):
        return {"image": image, "source": "s", "tool": "bottle", "task": task, "object": obj,
                "candidates": 5, "box_hit": box_hit, "gesture_ok": True, "KLD": 1.0,
                "SIM": 0.5, "NSS": 1.0, "auto_choice_ok": False, "auto_hit": False,
                "named_choice_ok": named_ok, "named_hit": named_ok,
                "candidate_recall": recall}
    # image a: four bottles, every one "found" (the same choice four times) and two in the
    # candidates; image b: one bottle, not found and not a candidate
    rows = [row("a", k, t, k == 0, True, k < 2) for k in range(4) for t in ("hold", "open")]
    rows += [row("b", 0, t, False, False, False) for t in ("hold", "open")]
    s = summarise(rows)["all"]
    assert s["cases"] == 10 and s["box_hit"] == pytest.approx(2 / 10)
    assert s["multi_object_cases"] == 4  # a × 2 tasks, b × 2 tasks
    assert s["named_choice_ok_multi"] == pytest.approx(0.5)  # not 8 / 10
    assert s["depth_objects"] == 5 and s["candidate_recall"] == pytest.approx(2 / 5)


@pytest.mark.slow
def test_the_real_validation_scores_the_model(real_predictor, shared):
    from gaafdex_core.evaluate_real import evaluate_real, format_real

    result = evaluate_real(ANNOTATIONS, shared, predictor=real_predictor,
                           sources=["umd_ood", "ycbv"])
    rows = result["rows"]
    assert len(rows) == sum(1 for im, _, _ in cases(load_real_annotations(ANNOTATIONS))
                            if im.source in ("umd_ood", "ycbv"))
    images = {im.id: im for im in load_real_annotations(ANNOTATIONS)}
    for r in rows:
        obj = next(o for o in images[r["image"]].objects if o.tool == r["tool"])
        u, v = r["box_contact"]  # the map is kept on the object's box
        assert obj.box[0] <= u < obj.box[2] and obj.box[1] <= v < obj.box[3]
        assert r["box_hit"] == bool(region_mask(obj.regions[r["task"]], images[r["image"]].size)
                                    [v, u])
    assert result["per_source"]["ycbv"]["multi_object_cases"] == 13
    assert all(r["candidate_recall"] is None for r in rows)  # no depth in these sources
    hits = np.mean([r["box_hit"] for r in rows])
    assert result["overall"]["box_hit"] == pytest.approx(hits)
    assert "| ycbv |" in format_real(result)
    with pytest.raises(InputError, match="--sources"):
        evaluate_real(ANNOTATIONS, shared, predictor=real_predictor, sources=["nope"])
    # ours: the gesture of the tool classifier's likeliest tool of the task, on the same boxes
    from gaafdex_core.evaluate_real import image_capture
    from gaafdex_core.objects import Target
    from gaafdex_core.taxonomy import gesture_for

    try:
        real_predictor.gesture_from = "tool"
        by_tool = evaluate_real(ANNOTATIONS, shared, predictor=real_predictor,
                                sources=["umd_ood"])
    finally:
        real_predictor.gesture_from = "heads"
    assert by_tool["gesture_from"] == "tool" and "tool classifier's tool" in format_real(by_tool)
    clf = real_predictor.tool_classifier
    for r in by_tool["rows"]:
        im = images[r["image"]]
        obj = im.objects[r["object"]]
        cap = image_capture(im, shared)
        emb = real_predictor.embeddings(real_predictor.tool_images(
            cap, [Target.from_box(list(obj.box), cap)]))[0]
        assert r["gesture"] == clf.task_gesture(emb, r["task"])[0]
        assert r["gesture_ok"] == (r["gesture"] == gesture_for(r["task"], r["tool"]))


def test_real_corrections_are_an_export_the_training_loop_reads(shared, tmp_path, capfd):
    from gaafdex_core.data.corrections import CorrectionSet
    from gaafdex_core.objects import crop_box
    from gaafdex_core.taxonomy import gesture_for

    out = tmp_path / "real_corr"
    assert main(["real", "corrections", str(ANNOTATIONS), "--shared", str(shared), "--out",
                 str(out), "--images", "umd_knife_01", "gqcnn_clutter_1"]) == 0
    images = {im.id: im for im in load_real_annotations(ANNOTATIONS, shared)}
    wanted = [(im, obj, task) for im, obj, task in cases(images.values())
              if im.id in ("umd_knife_01", "gqcnn_clutter_1")]
    corr = CorrectionSet.load(out, quiet=True)
    assert len(corr) == len(wanted) == 2 + 4 * 2  # the knife's hold and clamp, 4 bottles × 2
    for i, s in enumerate(corr.samples):
        im = images[s.capture_id.rsplit("_", 1)[0]]
        obj = im.objects[int(s.capture_id.rsplit("_", 1)[1])]
        assert s.status == "corrected" and s.gesture_id == gesture_for(s.task, obj.tool)
        u0, v0, u1, v1 = crop_box(obj.box)  # the tool's crop, as the model sees it
        image, heat = corr.image(i), corr.heatmap(i)
        assert image.shape[:2] == heat.shape == (v1 - v0, u1 - u0)
        v, u = np.unravel_index(int(np.argmax(heat)), heat.shape)  # the peak on the region
        assert region_mask(obj.regions[s.task], im.size)[v + v0, u + u0]
    assert main(["real", "corrections", str(ANNOTATIONS), "--shared", str(shared), "--out",
                 str(tmp_path / "x"), "--images", "nope"]) == 2
    assert "--images" in capfd.readouterr().err
