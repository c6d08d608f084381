"""Correction records without the app: the store's revisions, schema migration, a bad grasp
named by its field, and the export (with and without the capture's image)."""

import json

import pyarrow.parquet as pq
import pytest

from gaafdex_core.capture import save_capture
from gaafdex_core.errors import InputError
from gaafdex_core.export import export
from gaafdex_core.proposal import Grasp
from gaafdex_core.records import ConflictError, ReviewStore


def test_save_load_and_a_stale_revision(tmp_path, record_factory):
    store = ReviewStore(tmp_path)
    rec = store.save(record_factory("press", "accepted"), expected_revision=0)
    assert rec.revision == 1 and store.status(rec.record_id) == "accepted"
    back = store.load(rec.record_id)
    assert back.grasp == rec.grasp and isinstance(back.grasp, Grasp)
    with pytest.raises(ConflictError, match="revision 1"):
        store.save(record_factory("press", "rejected"), expected_revision=0)
    assert store.statuses() == {rec.record_id: "accepted"}


def test_older_schemas_are_migrated_and_a_bad_grasp_is_named(tmp_path, record_factory):
    store = ReviewStore(tmp_path)
    rec = store.save(record_factory("hold", "corrected"), expected_revision=0)
    obj = json.loads(store.path(rec.record_id).read_text())
    for key in ("grasp", "proposed"):  # schema 2 called the pixel fingertip_pixel
        obj[key]["fingertip_pixel"] = obj[key].pop("contact_pixel")
    store.path(rec.record_id).write_text(json.dumps(dict(obj, schema_version=2)))
    migrated = store.load(rec.record_id)
    assert migrated.schema_version == 5 and migrated.grasp == rec.grasp
    obj = rec.to_json()
    obj["grasp"]["joints"]["R_index_proximal_joint"] = 9.0
    store.path(rec.record_id).write_text(json.dumps(obj))
    with pytest.raises(InputError, match=r"field 'grasp.joint R_index_proximal_joint'"):
        store.load(rec.record_id)
    obj = rec.to_json()
    del obj["proposed"]["T_world_hand"]
    store.path(rec.record_id).write_text(json.dumps(obj))
    with pytest.raises(InputError, match=r"field 'proposed.T_world_hand'"):
        store.load(rec.record_id)
    # schema 3 had no object (migrated as the whole image); a bad object is named
    obj = dict(rec.to_json(), schema_version=3)
    del obj["object"]
    store.path(rec.record_id).write_text(json.dumps(obj))
    assert store.load(rec.record_id).object is None
    for bad, field in (({"id": 1, "box": [5, 5, 2, 9]}, "object.box"),
                       ({"id": "x", "box": [1, 2, 3, 4]}, "object.id"), ([1, 2], "object")):
        store.path(rec.record_id).write_text(json.dumps(dict(rec.to_json(), object=bad)))
        with pytest.raises(InputError, match=rf"field '{field}'"):
            store.load(rec.record_id)


def test_export_with_and_without_the_capture_image(tmp_path, record_factory,
                                                   capture_factory):
    cap = capture_factory(tool="drill", capture_id="with_image")
    folder = save_capture(cap, tmp_path / "captures" / "with_image")
    store = ReviewStore(tmp_path / "review")
    store.save(record_factory("press", "accepted", capture=cap,
                              capture_path=str(folder)), expected_revision=0)
    store.save(record_factory("hold", "rejected", reject_reason="blurred"),
               expected_revision=0)
    store.save(record_factory("click", "draft", gesture_id=9), expected_revision=0)
    paths = export(store)
    rows = pq.read_table(paths["parquet"]).to_pylist()
    assert [(r["task"], r["status"]) for r in rows] == [("hold", "rejected"),
                                                       ("press", "accepted")]
    by_task = {r["task"]: r for r in rows}
    assert by_task["press"]["export_image"] == "egocentric/press/drill/with_image.png"
    assert by_task["hold"]["export_image"] is None and by_task["hold"]["reject_reason"]
    for r in rows:
        assert set(r) >= {"contact_pixel", "proposed_contact_pixel", "T_world_hand",
                          "proposed_T_world_hand", "joints_json", "gesture_id"}
        assert len(r["T_world_hand"]) == 16
    coco = json.loads(paths["coco"].read_text())
    assert [i["file_name"] for i in coco["images"]] == [by_task["press"]["export_image"]]
    assert coco["annotations"][0]["keypoints"] == [*by_task["press"]["contact_pixel"], 2]


def test_records_carry_the_arm_target_and_the_execution_into_the_export(tmp_path,
                                                                        record_factory):
    import numpy as np

    store = ReviewStore(tmp_path)
    execution = {"url": "tcp://127.0.0.1:5020?id=1", "result": "stable", "success": True,
                 "fingers": {"index": {"angle": 540, "force_g": 230.0, "time_s": 0.7,
                                       "reason": "settled", "contact_angle": 566}},
                 "preshape_s": 1.5, "close_s": 0.7, "time_to_stable_s": 2.2, "samples": 220,
                 "sample_hz": 96.0, "message": ""}
    rec = store.save(record_factory("press", "accepted", execution=execution),
                     expected_revision=0)
    back = store.load(rec.record_id)
    assert back.execution == execution
    T = np.asarray(back.arm["T_base_flange"]) @ np.asarray(back.arm["T_flange_hand"])
    np.testing.assert_allclose(T, back.grasp.T_world_hand, atol=1e-9)
    row = pq.read_table(export(store)["parquet"]).to_pylist()[0]
    assert row["execution_result"] == "stable" and row["execution_success"] is True
    assert row["execution_time_to_stable_s"] == 2.2
    assert json.loads(row["execution_json"])["fingers"]["index"]["force_g"] == 230.0
    assert row["arm_ur_pose"] == back.arm["ur_pose"] and len(row["arm_T_base_flange"]) == 16
    obj = back.to_json()
    obj["execution"] = {"result": 3, "fingers": {}}
    store.path(rec.record_id).write_text(json.dumps(obj))
    with pytest.raises(InputError, match=r"field 'execution.result'"):
        store.load(rec.record_id)
