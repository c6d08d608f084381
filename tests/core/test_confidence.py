"""The proposals' confidence: its parts from real maps and depth, the calibration's fit and
file, the measures, and the confidence in proposals, records and the export."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gaafdex_core.confidence import (
    PART_WORDS,
    PARTS,
    auroc,
    calibration_path,
    choice_margin,
    depth_parts,
    expected_calibration_error,
    fit_calibration,
    gesture_parts,
    load_calibration,
    map_parts,
    maps_agree,
)
from gaafdex_core.errors import InputError
from gaafdex_core.export import export
from gaafdex_core.proposal import GraspProposal, check_confidence
from gaafdex_core.records import CorrectionRecord, ReviewStore, record_id
from tests.fakes import FakePredictor, one_part_calibration, tabletop


def gaussian(shape, at, sigma):
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    return np.exp(-((xx - at[0]) ** 2 + (yy - at[1]) ** 2) / (2 * sigma ** 2))


def test_a_concentrated_map_scores_higher_than_a_spread_one():
    tight = map_parts(gaussian((120, 160), (80, 60), 3))
    wide = map_parts(gaussian((120, 160), (80, 60), 30))
    two = map_parts(gaussian((120, 160), (30, 60), 4) + gaussian((120, 160), (130, 60), 4))
    assert tight["heat_concentration"] > wide["heat_concentration"]
    assert tight["heat_peak_share"] > 0.95 and wide["heat_peak_share"] < 0.3
    assert 0.4 < two["heat_peak_share"] < 0.6  # half the heat on the other blob
    assert map_parts(np.zeros((10, 10))) == {"heat_concentration": 0.0, "heat_peak_share": 0.0}


def test_the_choice_margin_and_the_gesture_parts():
    assert choice_margin([0.8, 0.2, 0.4], 0) == pytest.approx(0.5)
    assert choice_margin([0.4, 0.4], 1) == 0.0
    assert choice_margin([0.9], 0) is None and choice_margin([], 0) is None
    scores = [0.0] * 14
    scores[3], scores[5] = 0.6, 0.3
    assert gesture_parts(scores, 3, given=False) == pytest.approx(
        {"gesture_probability": 0.6, "gesture_margin": 0.3})
    assert gesture_parts(scores, 5, given=True) == {"gesture_probability": 1.0,
                                                     "gesture_margin": 1.0}


def test_depth_at_the_contact_falls_with_holes_and_is_none_without_depth():
    cap, _ = tabletop()
    u, v = 160, 120
    assert cap.valid_depth[v - 7:v + 8, u - 7:u + 8].all()
    full = depth_parts(cap, (u, v), None)
    assert full["depth_at_contact"] == 1.0 and full["normal_agreement"] > 0.9
    holed = cap.depth_m.copy()
    holed[v - 3:v + 4, u - 3:u + 4] = np.nan
    from dataclasses import replace
    part = depth_parts(replace(cap, depth_m=holed), (u, v), None)
    assert part["depth_at_contact"] == pytest.approx(1 - 49 / 225)
    none = depth_parts(replace(cap, depth_m=np.full_like(holed, np.nan)), (u, v), None)
    assert none == {"depth_at_contact": None, "normal_agreement": None, "hand_clearance": None}


def test_the_fit_is_calibrated_and_the_weakest_part_is_the_one_that_lowers_it():
    rng = np.random.default_rng(0)
    n = 4000
    task = rng.uniform(0, 1, n)
    gesture = rng.uniform(0, 1, n)
    contact_ok = rng.uniform(0, 1, n) < 1 / (1 + np.exp(-6 * (task - 0.5)))
    gesture_ok = rng.uniform(0, 1, n) < 1 / (1 + np.exp(-2 * (gesture - 0.3)))
    accepted = contact_ok & gesture_ok
    rows = [{"task_probability": t, "gesture_probability": g} for t, g in zip(task, gesture,
                                                                                strict=True)]
    cal = fit_calibration(rows[:3000], contact_ok[:3000], gesture_ok[:3000])
    p = [cal.probability(r) for r in rows[3000:]]
    ece, table = expected_calibration_error(p, accepted[3000:])
    assert ece < 0.05 and sum(b["n"] for b in table) == 1000
    assert auroc(p, accepted[3000:]) > 0.75
    contact = [cal.contact.probability(r) for r in rows[3000:]]
    assert auroc(contact, contact_ok[3000:]) > 0.8
    wc = dict(zip(PARTS, cal.contact.weights, strict=True))
    wg = dict(zip(PARTS, cal.gesture.weights, strict=True))
    assert wc["task_probability"] > 0 and wc["gesture_probability"] == 0  # each its own
    assert wg["gesture_probability"] > 0 and wg["task_probability"] == 0
    assert wc["depth_at_contact"] == 0  # never seen: no weight, and a missing part is average
    low_task = cal.assess({"task_probability": 0.05, "gesture_probability": 0.9})
    assert low_task["weakest"] == "task_probability"
    assert low_task["why"] == PART_WORDS["task_probability"] == "task unlikely here"
    assert low_task["probability"] < cal.probability({"task_probability": 0.9,
                                                      "gesture_probability": 0.9})
    check_confidence(low_task, "x")  # what it writes, it reads


def test_the_measures_on_known_values():
    assert auroc([0.9, 0.8, 0.1], [True, True, False]) == 1.0
    assert auroc([0.1, 0.9], [True, False]) == 0.0
    assert auroc([0.5, 0.5], [True, False]) == 0.5
    assert auroc([0.5], [True]) is None
    ece, _ = expected_calibration_error([0.9] * 10, [True] * 9 + [False])
    assert ece == pytest.approx(0.0)
    ece, _ = expected_calibration_error([0.9] * 10, [False] * 10)
    assert ece == pytest.approx(0.9)


def test_a_fit_needs_both_outcomes():
    with pytest.raises(InputError, match="outcomes"):
        fit_calibration([{"task_probability": 0.5}] * 3, [True] * 3, [True, False, True])


def test_a_calibration_file_round_trips_and_a_bad_one_is_named(tmp_path):
    cal = fit_calibration([{"task_probability": x, "gesture_margin": x}
                           for x in (0.1, 0.2, 0.8, 0.9)],
                          [False, False, True, True], [False, True, False, True],
                          fitted_on="four rows")
    path = calibration_path(tmp_path / "model.json")
    assert path.name == "model.confidence.json"
    cal.save(path)
    back = load_calibration(path)
    assert back.probability({"task_probability": 0.7}) == pytest.approx(
        cal.probability({"task_probability": 0.7}))
    assert back.fitted_on == "four rows"
    good = json.loads(path.read_text())
    for model, field, bad in (("contact", "weights", [1.0] * 3),
                              ("gesture", "scale", [0.0] * len(PARTS)),
                              ("contact", "mean", [float("nan")] * len(PARTS)),
                              ("gesture", "bias", "one")):
        path.write_text(json.dumps(dict(good, **{model: dict(good[model], **{field: bad})})))
        with pytest.raises(InputError, match=rf"{model}\.{field}"):
            load_calibration(path)
    for field, bad in (("parts", [*PARTS[:-1], "luck"]), ("parts", [*PARTS[:-1], PARTS[0]]),
                       ("parts", [[1]] * len(PARTS)), ("format", "pickle"),
                       ("contact", "a number")):
        path.write_text(json.dumps(dict(good, **{field: bad})))
        with pytest.raises(InputError, match=field):
            load_calibration(path)
    # a file written before maps_agree existed (version 2, its eleven parts) still loads,
    # and the new part weighs nothing in it
    old = {**good, "version": 2, "parts": list(PARTS[:-1]),
           **{m: {k: (v[:-1] if isinstance(v, list) else v) for k, v in good[m].items()}
              for m in ("contact", "gesture")}}
    path.write_text(json.dumps(old))
    back = load_calibration(path)
    for agree in (0.0, 1.0):
        assert back.probability({"task_probability": 0.7, "maps_agree": agree}) == pytest.approx(
            cal.probability({"task_probability": 0.7}))


def test_maps_agree_is_one_where_the_peaks_meet_and_falls_with_their_distance():
    a = gaussian((100, 200), (50, 50), 4)
    assert maps_agree(a, a) == pytest.approx(1.0)
    far = maps_agree(a, gaussian((100, 200), (150, 50), 4), box=[0, 0, 200, 100])
    near = maps_agree(a, gaussian((100, 200), (60, 50), 4), box=[0, 0, 200, 100])
    assert far == pytest.approx(1 - 100 / np.hypot(200, 100), abs=1e-6) and near > far
    assert maps_agree(a, None) is None and maps_agree(a, np.zeros_like(a)) is None


def test_the_confidence_is_in_the_proposal_the_record_and_the_export(tmp_path):
    cap, _ = tabletop()
    proposal, _ = FakePredictor(calibration=one_part_calibration()).predict(cap, "hold")
    conf = proposal.confidence
    assert conf is not None and set(conf["parts"]) == set(PARTS)
    want = FakePredictor.task_score(cap.capture_id, "hold")
    assert conf["parts"]["task_probability"] == pytest.approx(want, abs=1e-4)
    assert conf["probability"] == pytest.approx(1 / (1 + np.exp(-4 * (want - 0.5))), abs=1e-3)
    back = GraspProposal.from_json(proposal.to_json())
    assert back.confidence == conf
    old = {k: v for k, v in proposal.to_json().items() if k != "confidence"}
    assert GraspProposal.from_json(old).confidence is None  # written before it existed
    with pytest.raises(InputError, match=r"confidence\.probability"):
        GraspProposal.from_json(dict(proposal.to_json(), confidence=dict(conf, probability=2)))
    with pytest.raises(InputError, match=r"confidence\.parts"):
        GraspProposal.from_json(dict(proposal.to_json(),
                                     confidence=dict(conf, parts={"luck": 0.5})))

    store = ReviewStore(tmp_path / "review")
    rec = CorrectionRecord(record_id(cap.capture_id, "hold"), cap.capture_id, "hold", None,
                           "accepted", proposal.grasp, proposal.grasp, confidence=conf)
    store.save(rec, expected_revision=0, heatmap=np.ones((cap.height, cap.width), np.float32))
    assert store.load(rec.record_id).confidence == conf
    raw = json.loads(store.path(rec.record_id).read_text())
    del raw["confidence"]
    assert CorrectionRecord.from_json(raw).confidence is None  # an older record loads
    import pyarrow.parquet as pq

    table = pq.read_table(export(store)["parquet"]).to_pylist()
    assert table[0]["confidence"] == pytest.approx(conf["probability"])
    assert json.loads(table[0]["confidence_json"])["parts"] == conf["parts"]
