"""Closing the loop on a small case: scripted corrections through the review session make
the demo checkpoint better on held-out corrected scenes (benchmarks/retrain.py: full size)."""

from retrain import retrain_check  # benchmarks/retrain.py (pytest: pythonpath)

# tools whose gestures the demo checkpoints got wrong in rendered scenes (the current one: 3
# of 5 held-out scenes right before the fine-tuning)
SCENES = [("kettle", ("click", "hold")), ("cup", ("hold",)), ("flashlight", ("click", "hold"))]
WEAK = [("click", "kettle"), ("hold", "kettle"), ("hold", "cup"), ("click", "flashlight"),
        ("hold", "flashlight")]


def test_fine_tuning_on_corrections_improves_held_out_scenes(tmp_path, backbone_weights):
    r = retrain_check(tmp_path, weak_per_pair=3, eval_per_pair=2, scene_repeats=3,
                      scenes=SCENES, weak_pairs=WEAK, epochs=3, workers=1, progress=False)
    assert r["corrected"] >= 8 and r["gesture_fixed"] >= 4
    before, after = r["before"]["held_out"], r["after"]["held_out"]
    assert before["records"] == after["records"] >= 3
    assert after["fine"]["KLD"] < before["fine"]["KLD"]
    assert after["gesture_accuracy"] > before["gesture_accuracy"]
    # and the original synthetic test split does not get worse by more than the margin
    bt, at = r["before"]["test"], r["after"]["test"]
    assert at["fine"]["KLD"] <= bt["fine"]["KLD"] + 0.1
    assert at["gesture_accuracy"]["overall"] >= bt["gesture_accuracy"]["overall"] - 0.2
