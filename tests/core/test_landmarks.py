import json
import shutil

import numpy as np
import pytest

from gaafdex_core.cli import main
from gaafdex_core.data.fah import read_landmarks

pytest.importorskip("mediapipe", reason="the [hands] extra (mediapipe 0.10.14) is not installed")


def test_landmarks_command_on_a_real_photo(shared, tmp_path, capsys):
    folder = tmp_path / "ds" / "Seen/trainset/exocentric/hold/cup"
    folder.mkdir(parents=True)
    shutil.copy(shared / "reference/hands/mediapipe_woman_hands.jpg", folder / "woman.jpg")
    (folder / "blank.jpg").write_bytes((folder / "woman.jpg").read_bytes())
    import cv2

    cv2.imwrite(str(folder / "blank.jpg"), np.full((240, 320, 3), 128, np.uint8))
    assert main(["landmarks", str(tmp_path / "ds")]) == 0
    assert "1 of 2 exocentric images have a hand" in capsys.readouterr().out
    rec = json.loads((folder / "woman.landmarks.json").read_text())
    assert rec["hands"] == 2 and rec["source"] == "mediapipe 0.10.14"
    lm = read_landmarks(folder / "woman.landmarks.json")
    w, h = rec["image_size"]
    assert (w, h) == (640, 960) and lm.shape == (21, 2)
    assert np.all((lm >= 0) & (lm <= [w, h]))
    assert np.ptp(lm, axis=0).min() > 40  # a whole hand, not a speck
    from gaafdex_core.funcfinger import func_extract

    assert func_extract(lm).tip is not None
    assert read_landmarks(folder / "blank.landmarks.json") is None
