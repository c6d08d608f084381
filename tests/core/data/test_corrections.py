"""Exported corrections as training data: the dataset, round trips through pandas / pyarrow /
Hugging Face datasets, older schema versions, fine-tuning and evaluation on corrections."""

import json
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from fakes import FakePredictor

from gaafdex_app.predictions import PredictionCache
from gaafdex_app.scenes import SceneCloud, scan_scenes
from gaafdex_app.session import ReviewSession
from gaafdex_core.assets import sample_scenes_dir
from gaafdex_core.cli import main
from gaafdex_core.data.corrections import CorrectionSet
from gaafdex_core.errors import InputError
from gaafdex_core.export import export
from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT
from gaafdex_core.records import ReviewStore

SAMPLE_SCENES = sample_scenes_dir()
SCENES = ("drill_press_hold", "mouse_click", "cup_hold")


@pytest.fixture(scope="module")
def review(tmp_path_factory):
    """A review folder with one record of each status, exported."""
    root = tmp_path_factory.mktemp("corr")
    for name in SCENES:
        shutil.copytree(SAMPLE_SCENES / name, root / "scenes" / name)
    entries = scan_scenes(root / "scenes")
    at = {e.capture_id: i for i, e in enumerate(entries)}
    s = ReviewSession(entries, ReviewStore(root / "review"), PredictionCache(FakePredictor()),
                      operator="t")
    s.open_scene(at["drill_press_hold"], "press")
    s.accept()
    s.open_scene(at["drill_press_hold"], "hold")
    s.set_gesture(4)
    cloud = SceneCloud(s.capture, 20_000)
    T = s.capture.T_world_camera
    target = cloud.points[len(cloud.points) // 2]
    assert s.pick_contact(cloud, T[:3, 3], target - T[:3, 3])
    s.accept()
    s.open_scene(at["mouse_click"], "click")
    s.reject("off the button")
    s.open_scene(at["cup_hold"], "hold")
    s.skip()
    export(ReviewStore(root / "review"))
    return root


def test_the_dataset_keeps_accepted_and_corrected(review, capsys):
    cs = CorrectionSet.load(review / "review")
    assert "2 records used" in capsys.readouterr().out
    assert cs.left_out == {"rejected": 1, "skipped": 1}
    by_id = {s.record_id: i for i, s in enumerate(cs.samples)}
    assert set(by_id) == {"drill_press_hold__press", "drill_press_hold__hold"}
    i = by_id["drill_press_hold__hold"]
    s = cs.samples[i]
    assert s.status == "corrected" and s.gesture_id == 4 and s.tool == "drill"
    img, heat = cs.image(i), cs.heatmap(i)
    rec = json.loads((review / "review/records/drill_press_hold__hold.json").read_text())
    u, v = rec["grasp"]["contact_pixel"]
    # a record on an object is exported as the object's crop (the model's view of it)
    import pyarrow.parquet as pq

    row = next(r for r in pq.read_table(review / "review/export/corrections.parquet")
               .to_pylist() if r["record_id"] == s.record_id)
    u0, v0, u1, v1 = row["export_crop"] or (0, 0, 640, 480)
    assert row["object_box"] == (rec["object"] or {}).get("box")
    assert img.shape == (v1 - v0, u1 - u0, 3) and heat.shape == (v1 - v0, u1 - u0)
    assert np.unravel_index(np.argmax(heat), heat.shape) == (v - v0, u - u0)  # on the click
    j = by_id["drill_press_hold__press"]
    assert cs.samples[j].status == "accepted" and cs.heatmap(j).max() > 0.9
    train_part, held = cs.split(holdout_every=2)
    assert len(train_part) + len(held) == 2 and len(held) == 0  # one per task × tool
    assert len(cs.split(holdout_every=1)[1]) == 2


def test_round_trips_through_pandas_pyarrow_and_datasets(review, tmp_path, monkeypatch):
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")  # read at import: nothing from the hub
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf_home"))
    import datasets
    import pandas as pd

    path = review / "review/export/corrections.parquet"
    rows = pq.read_table(path).to_pylist()
    assert len(rows) == 4 and {r["status"] for r in rows} == {"accepted", "corrected",
                                                              "rejected", "skipped"}
    df = pd.read_parquet(path)
    hf = datasets.Dataset.from_parquet(str(path), cache_dir=str(tmp_path / "hf"))
    assert list(df.columns) == list(rows[0]) == hf.column_names
    for k, row in enumerate(rows):
        for col, value in row.items():
            from_pandas = df[col].iloc[k]
            if isinstance(from_pandas, np.ndarray):
                from_pandas = from_pandas.tolist()
            elif from_pandas is None or (isinstance(from_pandas, float) and np.isnan(from_pandas)):
                from_pandas = None
            elif isinstance(from_pandas, np.generic):
                from_pandas = from_pandas.item()
            assert from_pandas == value, (col, from_pandas, value)
            assert hf[k][col] == value, col
    # written back by pandas, it is still a readable export
    out = tmp_path / "export"
    shutil.copytree(review / "review/export", out)
    df.to_parquet(out / "corrections.parquet")
    assert len(CorrectionSet.load(out, quiet=True)) == 2


def test_an_older_or_newer_schema_is_named(review, tmp_path):
    out = tmp_path / "export"
    shutil.copytree(review / "review/export", out)
    table = pq.read_table(out / "corrections.parquet")
    old = table.set_column(table.column_names.index("schema_version"), "schema_version",
                           pa.array([1] * table.num_rows))
    pq.write_table(old, out / "corrections.parquet")
    with pytest.raises(InputError, match=r"schema_version.*1") as err:
        CorrectionSet.load(out)
    assert "corrections.parquet" in str(err.value)
    # version-1 records are read and migrated; an unknown version is refused by name
    store = ReviewStore(tmp_path / "store")
    rec = json.loads((review / "review/records/drill_press_hold__hold.json").read_text())
    rec.update(schema_version=1)
    for key in ("heatmap_source", "capture_path"):
        rec.pop(key)
    store.path(rec["record_id"]).write_text(json.dumps(rec))
    migrated = store.load(rec["record_id"])
    assert migrated.schema_version == 5 and migrated.heatmap_source == "corrected"
    rec.update(schema_version=7)
    store.path(rec["record_id"]).write_text(json.dumps(rec))
    with pytest.raises(InputError, match=r"schema_version.*7"):
        store.load(rec["record_id"])


def test_fine_tune_and_evaluate_on_corrections(review, tmp_path, capsys, backbone_weights):
    from gaafdex_core.data.synth.dataset import generate_dataset

    weak = tmp_path / "weak"
    generate_dataset(weak, per_pair=2, seed=3, pairs=[("press", "drill"), ("hold", "drill")],
                     workers=1, progress=False)
    run = tmp_path / "run"
    assert main(["train", "--data", str(weak), "--out", str(run), "--epochs", "1",
                 "--corrections", str(review / "review"), "--quiet"]) == 2
    assert "--init" in capsys.readouterr().err
    assert main(["train", "--data", str(weak), "--out", str(run), "--epochs", "1",
                 "--corrections", str(review / "review"), "--holdout-every", "0",
                 "--init", str(DEMO_CHECKPOINT), "--quiet", "--val-every", "2"]) == 0
    log = json.loads((run / "log.jsonl").read_text().splitlines()[-1])
    assert log["losses"]["corr_fine"] > 0 and log["losses"]["corr_gesture"] > 0
    assert main(["evaluate", "--corrections", str(review / "review"), "--part", "all",
                 "--checkpoint", str(run / "epoch_000"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "2 corrected records (all)" in out and "| KLD" in out
    assert main(["evaluate", "--corrections", str(tmp_path / "nowhere")]) == 2
    assert "corrections.parquet" in capsys.readouterr().err


def test_a_broken_export_is_a_clear_error(review, tmp_path):
    out = tmp_path / "export"
    shutil.copytree(review / "review/export", out)
    (out / "egocentric/press/drill/drill_press_hold.png").unlink()  # an accepted record's
    with pytest.raises(InputError, match="export_image"):
        CorrectionSet.load(out, quiet=True)
    (out / "corrections.parquet").write_bytes(b"PAR1 not really")
    with pytest.raises(InputError, match="a Parquet file") as err:
        CorrectionSet.load(out, quiet=True)
    assert "corrections.parquet" in str(err.value)
