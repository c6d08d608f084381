"""The tool classifier (issue 33): it learns labelled crop features, reads back what it wrote,
refuses a malformed file naming the field, and the demo's picks the named tool's candidate."""

import json

import numpy as np
import pytest

from gaafdex_core.confidence import choice_margin
from gaafdex_core.errors import InputError
from gaafdex_core.model.tool_id import (
    FILL_RGB,
    NONE,
    box_only,
    classifier_path,
    fit_classifier,
    load_classifier,
)


def clusters(seed: int = 0, per: int = 20, dim: int = 32):
    """Unit vectors around three directions, labelled drill, cup and none."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(3, dim))
    x = np.concatenate([c + 0.3 * rng.normal(size=(per, dim)) for c in centres])
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return x, ["drill"] * per + ["cup"] * per + [NONE] * per, centres


def test_the_classifier_learns_and_reads_back(tmp_path):
    x, labels, _centres = clusters()
    clf = fit_classifier(x, labels, backbone="test")
    assert clf.classes == ("cup", "drill", "none")  # in CLASSES order
    test, _, _ = clusters(seed=0, per=5)
    pred = np.array(clf.classes)[np.argmax(clf.probabilities(test), axis=1)]
    assert list(pred) == ["drill"] * 5 + ["cup"] * 5 + [NONE] * 5
    assert clf.tool_scores(test[:1], "drill")[0] > 0.8
    assert clf.tool_scores(test[:1], "kettle")[0] == 0.0  # never seen: no score
    back = load_classifier(clf.save(tmp_path / "x.tools.json"))
    np.testing.assert_allclose(back.probabilities(test), clf.probabilities(test), atol=1e-4)
    assert next(iter(back.top(test[0]))) == "drill" and next(iter(back.top(test[5]))) == "cup"
    assert clf.context == back.context == "box"  # the crops' context travels with it
    doc = json.loads((tmp_path / "x.tools.json").read_text())
    del doc["context"]  # a file from before the field: fitted on the plain crops
    (tmp_path / "old.tools.json").write_text(json.dumps(doc))
    assert load_classifier(tmp_path / "old.tools.json").context == "crop"


def test_box_only_keeps_the_box_and_fills_the_rest():
    image = np.random.default_rng(0).integers(0, 256, (40, 60, 3), dtype=np.uint8)
    before = image.copy()
    out = box_only(image, (10, 5, 30, 25))
    np.testing.assert_array_equal(out[5:25, 10:30], image[5:25, 10:30])
    assert (out[:5] == FILL_RGB).all() and (out[:, 30:] == FILL_RGB).all()
    assert (out[25:, :10] == FILL_RGB).all() and out.shape == image.shape
    np.testing.assert_array_equal(image, before)  # the input is not changed


def test_a_class_weighs_the_same_whatever_its_count():
    x, labels, _ = clusters(per=20)
    keep = [i for i, lab in enumerate(labels) if lab != "cup" or i % 10 == 0]  # 2 cups
    clf = fit_classifier(x[keep], [labels[i] for i in keep], backbone="test")
    test, _, _ = clusters(seed=0, per=20)
    cups = test[20:40]
    assert (np.array(clf.classes)[np.argmax(clf.probabilities(cups), axis=1)] == "cup"
            ).mean() > 0.7


@pytest.mark.parametrize("change, field", [
    (lambda d: d.update(schema=7), "field 'schema'"),
    (lambda d: d.update(classes=["drill", "wrench", "none"]), "field 'classes'"),
    (lambda d: d["weights"][0].__setitem__(0, "0.1"), "field 'weights'"),
    (lambda d: d["weights"].pop(), "field 'weights'"),
    (lambda d: d.update(bias=[float("nan")] * 3), "field 'bias'"),
    (lambda d: d.update(counts=[1, 0, 2]), "field 'counts'"),
    (lambda d: d.update(image_size=True), "field 'image_size'"),
    (lambda d: d.update(context="mask"), "field 'context'"),
])
def test_a_malformed_classifier_is_refused_by_field(change, field, tmp_path):
    x, labels, _ = clusters()
    path = fit_classifier(x, labels, backbone="test").save(tmp_path / "c.tools.json")
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=field):
        load_classifier(path)


def test_the_classifier_lies_beside_its_checkpoint():
    assert classifier_path("a/b/ck.json").name == "ck.tools.json"
    assert classifier_path("a/b/ck.safetensors") == classifier_path("a/b/ck")


@pytest.mark.slow
def test_the_demo_chooses_by_its_tool_classifier(real_predictor):
    """With a tool named, the candidate of the highest P(tool) × task score is the one
    worked on (its crop seen in the classifier's context, outside its box filled), and
    every candidate lists its classes; --choose-by tool-alone chooses by P(tool) alone and
    --choose-by task by the task score (how often each is right: benchmarks/tool_id.py)."""
    from gaafdex_core.data.synth.render_samples import render_scene_sample
    from gaafdex_core.objects import Target, find_objects

    assert real_predictor.tool_classifier is not None  # shipped beside the demo
    rng = np.random.default_rng([4040, 0])
    capture, _ = render_scene_sample("drill", ("press",), rng, "drill_press", clutter=(3, 3),
                                     look="real")
    found = find_objects(capture)
    assert len(found.objects) > 1
    proposal, _ = real_predictor.predict(capture, "press", objects=found, tool="drill")
    cands = proposal.candidates
    assert all(set(c) >= {"id", "box", "score", "tool_score", "tools"} for c in cands)
    assert proposal.object["id"] == max(cands, key=lambda c: c["tool_score"] * c["score"])["id"]
    assert all(0 <= c["tool_score"] <= 1 and len(c["tools"]) == 3 for c in cands)
    assert proposal.confidence["parts"]["object_margin"] == pytest.approx(
        choice_margin([c["tool_score"] * c["score"] for c in cands],
                      [c["id"] for c in cands].index(proposal.object["id"])),
        abs=2e-3)  # the margin of what chose
    # the demo's own part memory is the confidence's second opinion; the map stays the heads'
    assert real_predictor.part_memory is None and real_predictor.opinion is not None
    from gaafdex_core.confidence import maps_agree

    target = Target.of(next(o for o in found.objects if o.id == proposal.object["id"]))
    other = real_predictor.memory_map(capture, target, "drill", "press", real_predictor.opinion)
    heads = real_predictor.target_maps(capture, "press", [target])[0]["fine"]
    assert proposal.confidence["parts"]["maps_agree"] == pytest.approx(
        maps_agree(heads, other, target.box), abs=1e-4)
    try:
        real_predictor.choose_by = "tool-alone"
        by_p, _ = real_predictor.predict(capture, "press", objects=found, tool="drill")
        real_predictor.choose_by = "task"
        by_task, _ = real_predictor.predict(capture, "press", objects=found, tool="drill")
    finally:
        real_predictor.choose_by = "tool"
    assert by_p.object["id"] == max(by_p.candidates, key=lambda c: c["tool_score"])["id"]
    assert by_task.object["id"] == max(by_task.candidates, key=lambda c: c["score"])["id"]
    assert "tool_score" not in by_task.candidates[0]
    targets = [Target.of(o) for o in found.objects]
    assert real_predictor.tool_classifier.context == "box"
    crops = real_predictor.tool_images(capture, targets)
    plain = real_predictor.target_images(capture, targets)
    assert [c.shape for c in crops] == [c.shape for c in plain]
    assert any((c != p).any() for c, p in zip(crops, plain, strict=True))  # neighbours hidden
    held = len(real_predictor._embeddings)
    again = real_predictor.embeddings(crops)  # the candidates were embedded once: kept
    assert len(real_predictor._embeddings) == held and again.shape[0] == len(crops)
    np.testing.assert_allclose(np.linalg.norm(again, axis=1), 1.0, atol=1e-5)


def test_the_task_gesture_is_the_likeliest_tool_that_goes_with_the_task():
    """``task_gesture``: FAH's gesture of the likeliest class that goes with the task, with
    ``none`` and the tools the task does not go with passed over."""
    from gaafdex_core.taxonomy import gesture_for

    x, labels, centres = clusters()
    labels = ["knife" if lab == "drill" else lab for lab in labels]  # knife, cup, none
    clf = fit_classifier(x, labels, backbone="test")
    knife, cup, none = (c / np.linalg.norm(c) for c in centres)
    assert gesture_for("hold", "knife") != gesture_for("hold", "cup")
    gid, tool, p = clf.task_gesture(cup, "hold")
    assert gid == gesture_for("hold", "cup") and tool == "cup" and p > 0.99
    gid, tool, _ = clf.task_gesture(knife, "hold")
    assert gid == gesture_for("hold", "knife") and tool == "knife"
    # a cup is likeliest but does not go with clamp: the knife is the likeliest that does
    gid, tool, p = clf.task_gesture(cup, "clamp")
    assert gid == gesture_for("clamp", "knife") and tool == "knife" and p < 0.01
    gid, _, _ = clf.task_gesture(none, "hold")  # none is likeliest, and passed over
    assert clf.probabilities(none[None])[0][clf.classes.index(NONE)] > 0.5
    assert gid in (gesture_for("hold", "knife"), gesture_for("hold", "cup"))
    assert clf.task_gesture(knife, "press") is None  # no class seen goes with press


@pytest.mark.slow
def test_with_gesture_from_tool_the_gesture_is_the_classified_tools(real_predictor):
    """``Predictor(gesture_from="tool")`` with no tool named: the gesture is FAH's for the
    task and the chosen object's likeliest tool of the task, and the proposal's model names
    it; a named tool still fixes the gesture; an unknown source is refused by its flag."""
    from gaafdex_core.data.synth.render_samples import render_scene_sample
    from gaafdex_core.objects import Target, find_objects
    from gaafdex_core.predict import Predictor
    from gaafdex_core.taxonomy import gesture_for

    rng = np.random.default_rng([4040, 0])
    capture, _ = render_scene_sample("drill", ("hold",), rng, "drill_hold", clutter=(3, 3),
                                     look="real")
    found = find_objects(capture)
    heads, _ = real_predictor.predict(capture, "hold", objects=found)
    assert "tool classifier" not in heads.model and heads.gesture_source == "heads"
    try:
        real_predictor.gesture_from = "tool"
        ours, _ = real_predictor.predict(capture, "hold", objects=found)
        named, _ = real_predictor.predict(capture, "hold", objects=found, tool="cup")
    finally:
        real_predictor.gesture_from = "heads"
    target = Target.of(next(o for o in found.objects if o.id == ours.object["id"]))
    emb = real_predictor.embeddings(real_predictor.tool_images(capture, [target]))[0]
    p = real_predictor.tool_classifier.probabilities(emb[None])[0]
    classes = real_predictor.tool_classifier.classes
    likeliest = next(classes[i] for i in np.argsort(-p)
                     if classes[i] != NONE and gesture_for("hold", classes[i]) is not None)
    assert ours.grasp.gesture_id == gesture_for("hold", likeliest)
    assert f"gesture of the tool classifier's {likeliest}" in ours.model
    said = f"tool classifier: {likeliest} ({p[classes.index(likeliest)]:.2f})"
    assert ours.gesture_source == said
    assert named.grasp.gesture_id == gesture_for("hold", "cup")
    assert "tool classifier" not in named.model and named.gesture_source == "tool: cup"
    with pytest.raises(InputError, match="--gesture-from"):
        Predictor(gesture_from="tools")
