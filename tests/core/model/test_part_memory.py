"""The few-shot part memory (issue 33, ours): built from the real annotations it puts a tool's
contact on its part, a prediction with it says so, it reads back unchanged, and a malformed
memory file is one clear line naming the file and the field."""

import json
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import save

from gaafdex_core.cli import main
from gaafdex_core.data.real import labelled_crops, load_real_annotations, region_mask
from gaafdex_core.errors import InputError
from gaafdex_core.evaluate_real import image_capture, peak
from gaafdex_core.model.part_memory import build_part_memory, load_part_memory
from gaafdex_core.objects import Target

ANNOTATIONS = Path(__file__).parents[3] / "data" / "real" / "annotations.json"
#: images of tools whose part the demo's heads miss with the box given (docs/real.md): the
#: knives' clamp and hold, the YCB drill's press, the flashlight's click
MEMORY_IMAGES = ["umd_knife_01", "umd_knife_03", "umd_knife_05", "umd_knife_08",
                 "ycbv_000002", "ycbv_000004", "gqcnn_single_object_0",
                 "gqcnn_single_object_3"]


@pytest.fixture(scope="module")
def memory_file(real_predictor, shared, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("memory") / "parts.safetensors"
    assert main(["real", "memory", str(ANNOTATIONS), "--shared", str(shared), "--out",
                 str(out), "--images", *MEMORY_IMAGES]) == 0
    return out


def test_a_memory_reads_back_unchanged(memory_file, real_predictor, shared):
    images = [im for im in load_real_annotations(ANNOTATIONS, shared) if im.id in MEMORY_IMAGES]
    built = build_part_memory(real_predictor.backbone, "dinov2_vits14",
                              labelled_crops(images, shared))
    read = load_part_memory(memory_file)
    assert read.exemplars == built.exemplars == sum(len(o.regions) for im in images
                                                    for o in im.objects)
    assert read.sources == ("gqcnn", "umd", "ycbv")
    pairs = {(o.tool, t) for im in images for o in im.objects for t in o.regions}
    assert set(read.parts) == set(built.parts) == pairs
    assert {("knife", "clamp"), ("drill", "press"), ("flashlight", "click")} <= pairs
    for key, (pos, neg) in built.parts.items():
        assert read.parts[key][0].shape == pos.shape and read.parts[key][1].shape == neg.shape
        np.testing.assert_allclose(read.parts[key][0], pos, atol=2e-3)  # stored as fp16


@pytest.mark.slow
def test_with_the_memory_the_contact_lands_on_the_part(memory_file, real_predictor, shared):
    from gaafdex_core.predict import Predictor

    with_memory = Predictor(part_memory=memory_file)
    hits = {"heads": [], "memory": []}
    for im in load_real_annotations(ANNOTATIONS, shared):
        if im.id not in MEMORY_IMAGES:
            continue
        cap = image_capture(im, shared)
        for obj in im.objects:
            target = Target.from_box(list(obj.box), cap)
            for task, region in obj.regions.items():
                mask = region_mask(region, im.size)
                heads = real_predictor.target_maps(cap, task, [target])[0]["fine"]
                remembered = with_memory.memory_map(cap, target, obj.tool, task)
                assert remembered is not None and remembered.shape == mask.shape
                for name, heat in (("heads", heads), ("memory", remembered)):
                    u, v = peak(heat)
                    hits[name].append(bool(mask[v, u]))
    # in-sample (the memory holds these very crops): it must put nearly every contact on
    # its part, where the heads put a third of them there (docs/real.md)
    assert np.mean(hits["memory"]) >= 0.8 > np.mean(hits["heads"]) + 0.2
    assert with_memory.memory_map(cap, target, "bottle", "open") is None  # not in memory


@pytest.mark.slow
def test_a_prediction_with_the_memory_names_it(memory_file, shared):
    from gaafdex_core.predict import Predictor

    im = next(i for i in load_real_annotations(ANNOTATIONS, shared)
              if i.id == "gqcnn_clutter_0")  # with depth; its flashlight not in the memory
    cap = image_capture(im, shared)
    obj = next(o for o in im.objects if o.tool == "flashlight")
    pred = Predictor(part_memory=memory_file)
    proposal, maps = pred.predict(cap, "click", target=Target.from_box(list(obj.box), cap),
                                  tool="flashlight")
    assert "part memory (" in (proposal.model or "")
    assert not np.array_equal(maps["fine"], maps["heads_fine"])
    u, v = proposal.grasp.contact_pixel
    assert obj.box[0] <= u < obj.box[2] and obj.box[1] <= v < obj.box[3]
    plain, _ = pred.predict(cap, "hold", target=Target.from_box(list(obj.box), cap),
                            tool="bottle")  # a pair it does not hold: the heads' map
    assert "part memory" not in (plain.model or "")


def _spoilt(tmp_path: Path, tensors: dict, meta) -> Path:
    path = tmp_path / "bad.safetensors"
    text = meta if isinstance(meta, str) else json.dumps(meta)
    path.write_bytes(save(tensors, metadata={"gaafdex_part_memory": text}))
    return path


GOOD_META = {"schema": 1, "backbone": "dinov2_vits14", "block": 9, "image_size": 224,
             "exemplars": 1, "sources": ["umd"]}
UNIT = np.eye(2, 4, dtype=np.float16)
BAD = {
    "not safetensors": (None, None, "bad.safetensors"),
    "no header": ({"knife/hold/part": UNIT, "knife/hold/other": UNIT}, "{", "part_memory"),
    "schema": ({"knife/hold/part": UNIT, "knife/hold/other": UNIT}, dict(GOOD_META, schema=7),
               "schema"),
    "block as text": ({"knife/hold/part": UNIT, "knife/hold/other": UNIT},
                      dict(GOOD_META, block="nine"), "block"),
    "unknown tool": ({"sword/hold/part": UNIT, "sword/hold/other": UNIT}, GOOD_META,
                     "sword/hold"),
    "unknown task": ({"knife/stab/part": UNIT, "knife/stab/other": UNIT}, GOOD_META, "stab"),
    "NaN": ({"knife/hold/part": np.full((2, 4), np.nan, np.float16),
             "knife/hold/other": UNIT}, GOOD_META, "knife/hold/part"),
    "no negatives": ({"knife/hold/part": UNIT}, GOOD_META, "knife/hold"),
    "two widths": ({"knife/hold/part": UNIT, "knife/hold/other": np.eye(2, 3, dtype=np.float16)},
                   GOOD_META, "knife/hold/"),
}


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_a_malformed_memory_is_one_clear_line(case, tmp_path):
    tensors, meta, field = BAD[case]
    if tensors is None:
        path = tmp_path / "bad.safetensors"
        path.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json at all}")
    else:
        path = _spoilt(tmp_path, tensors, meta)
    with pytest.raises(InputError) as err:
        load_part_memory(path)
    text = str(err.value)
    assert "bad.safetensors" in text and field in text and "\n" not in text


def test_the_cli_refuses_a_missing_memory_in_one_line(tmp_path, capfd):
    from gaafdex_core.assets import sample_scenes_dir

    scene = next(p for p in sorted(sample_scenes_dir().iterdir()) if p.is_dir())
    assert main(["predict", str(scene), "--task", "hold", "--part-memory",
                 str(tmp_path / "none.safetensors")]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none.safetensors" in err[0]


def test_synthetic_crops_put_their_part_on_the_tool_and_join_the_memory(real_predictor, shared):
    from gaafdex_core.data.real import real_memory
    from gaafdex_core.data.synth.part_crops import synthetic_part_crops
    from gaafdex_core.taxonomy import gesture_for

    pairs = [("press", "drill"), ("grip", "scissors")]
    crops = synthetic_part_crops(2, pairs=pairs)
    assert sorted({(c.task, c.tool) for c in crops}) == sorted(pairs) and len(crops) == 4
    for c in crops:
        assert c.heatmap.shape == c.image.shape[:2] and c.gesture_id == gesture_for(c.task,
                                                                                   c.tool)
        v, u = np.unravel_index(int(np.argmax(c.heatmap)), c.heatmap.shape)
        u0, v0, u1, v1 = c.object_box
        assert u0 <= u < u1 and v0 <= v < v1  # the part lies on the tool
    images = [im for im in load_real_annotations(ANNOTATIONS, shared) if im.id == "umd_knife_01"]
    memory = real_memory(images, shared, real_predictor.backbone, "dinov2_vits14",
                         synthetic=crops)
    assert memory.sources == ("synthetic", "umd") and memory.exemplars == 2 + 4
    assert set(memory.parts) == {("knife", "hold"), ("knife", "clamp"), *(
        (tool, task) for task, tool in pairs)}


def test_a_bad_scan_for_the_synthetic_crops_is_one_line_and_writes_nothing(shared, tmp_path,
                                                                           capsys):
    out = tmp_path / "parts.safetensors"
    bad = tmp_path / "drill.yaml"
    bad.write_text("tool: drill\nmesh: nowhere.obj\n")
    assert main(["real", "memory", str(ANNOTATIONS), "--shared", str(shared), "--out",
                 str(out), "--images", "umd_knife_01", "--synthetic", "1", "--scans",
                 str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "drill.yaml" in err[0] and not out.exists()
