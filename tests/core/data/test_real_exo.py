"""The real exocentric photos: the labels read with every field checked, and written into a
dataset's exocentric split with MediaPipe's hand in the crop's pixels."""

import json
from pathlib import Path

import pytest

from gaafdex_core.cli import main
from gaafdex_core.data.fah import read_landmarks
from gaafdex_core.data.real_exo import crop_box, load_real_exocentric, write_exocentric
from gaafdex_core.errors import InputError
from gaafdex_core.io import image_size

PHOTOS = Path(__file__).parents[3] / "data" / "real" / "exocentric.json"


def test_the_labelled_photos_read_and_are_in_the_shared_folder(shared):
    photos = load_real_exocentric(PHOTOS, shared)
    assert len(photos) >= 7
    assert {(p.task, p.tool) for p in photos} >= {("press", "spraybottle"), ("hold", "bottle"),
                                                  ("hold", "cup")}
    for p in photos:
        u0, v0, u1, v1 = crop_box(p)
        assert 0 <= u0 < u1 <= p.size[0] and 0 <= v0 < v1 <= p.size[1]


def good_doc() -> dict:
    return {"schema_version": 1, "photos": [{
        "id": "x", "file": "real_adapt/x.jpg", "source": "s", "size": [64, 48],
        "provenance": "made up", "task": "press", "tool": "spraybottle",
        "box": [10, 10, 50, 40]}]}


BAD = {
    "schema": (lambda d: d.update(schema_version=3), "field 'schema_version'"),
    "no photos": (lambda d: d.update(photos=[]), "field 'photos'"),
    "unknown tool": (lambda d: d["photos"][0].update(tool="wrench"), "field 'photos[0].tool'"),
    "a pair FAH has not": (lambda d: d["photos"][0].update(task="open"),
                           "a task FAH pairs with spraybottle"),
    "box outside": (lambda d: d["photos"][0].update(box=[10, 10, 80, 40]),
                    "field 'photos[0].box'"),
    "outside the shared folder": (lambda d: d["photos"][0].update(file="/etc/passwd"),
                                  "field 'photos[0].file'"),
    "duplicate id": (lambda d: d["photos"].append(dict(d["photos"][0])),
                     "field 'photos[1].id'"),
    "an unknown key": (lambda d: d["photos"][0].update(gesture=0), "photos[0].gesture"),
}


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_a_malformed_file_is_one_line(case, tmp_path, capfd):
    change, said = BAD[case]
    doc = good_doc()
    change(doc)
    path = tmp_path / "exo.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"exo\.json"):
        load_real_exocentric(path)
    assert main(["real", "exo", str(path), "--shared", str(tmp_path), "--out",
                 str(tmp_path / "ds")]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and said in err, err
    assert not (tmp_path / "ds").exists()


def test_a_missing_image_names_the_file_and_field(tmp_path):
    path = tmp_path / "exo.json"
    path.write_text(json.dumps(good_doc()))
    with pytest.raises(InputError, match=r"photos\[0\]\.file"):
        load_real_exocentric(path, tmp_path)


def test_written_crops_join_a_training_set_with_the_hand_in_their_pixels(shared, tmp_path,
                                                                          capfd):
    pytest.importorskip("mediapipe", reason="the [hands] extra is not installed")
    photos = [p for p in load_real_exocentric(PHOTOS, shared)
              if p.id in ("doh_demo_05", "epic_p01_16863")]
    assert main(["real", "exo", str(PHOTOS), "--shared", str(shared), "--out",
                 str(tmp_path / "ds")]) == 0
    out = capfd.readouterr().out
    assert f"{len(load_real_exocentric(PHOTOS))} real exocentric photos written" in out
    exo = tmp_path / "ds" / "Seen/trainset/exocentric"
    for p in photos:
        jpg = exo / p.task / p.tool / f"{p.tool}_real_{p.id}.jpg"
        w, h = image_size(jpg)
        u0, v0, u1, v1 = crop_box(p)
        assert min(w, h) >= 448 or (w, h) == (u1 - u0, v1 - v0)
        assert abs(w / h - (u1 - u0) / (v1 - v0)) < 0.02  # the crop, scaled as a whole
        lm = read_landmarks(jpg.with_name(f"{jpg.stem}.landmarks.json"))
        assert lm is not None, p.id  # found in the wider window
        inside = (lm >= 0) & (lm <= [w, h])
        assert inside.all(axis=1).mean() > 0.6  # the hand lies in the crop (its wrist may not)
        tip = lm[8]  # the index fingertip: on the spray's trigger, on the bottle's cap
        assert 0.2 * w < tip[0] < 0.9 * w and 0.05 * h < tip[1] < 0.7 * h, (p.id, tip, w, h)
    # only the crops: the crops alone, no landmarks
    n, found = write_exocentric(photos, shared, tmp_path / "bare", landmarks=False)
    assert (n, found) == (2, 0) and not list((tmp_path / "bare").rglob("*.landmarks.json"))
    # the trainer's scan reads them with their landmarks
    from gaafdex_core.data.fah import EXO_DIR, _scan

    scanned = _scan(tmp_path / "ds", EXO_DIR, with_landmarks=True)
    assert len(scanned) == len(load_real_exocentric(PHOTOS))
    assert sum(read_landmarks(im.landmarks_path) is not None for im in scanned) >= 5
