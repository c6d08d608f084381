import pytest

from gaafdex_core.errors import InputError
from gaafdex_core.taxonomy import (
    PAIR_GESTURE,
    TASKS,
    TOOLS,
    check_gesture_id,
    check_task,
    gesture_for,
    tasks_for_tool,
)


def test_tables_match_fah():
    assert len(TASKS) == 6 and len(TOOLS) == 18 and len(PAIR_GESTURE) == 23
    assert {t for t, _ in PAIR_GESTURE} == set(TASKS)
    assert {o for _, o in PAIR_GESTURE} == set(TOOLS)
    assert set(PAIR_GESTURE.values()) == set(range(14))
    assert gesture_for("press", "drill") == 0 and gesture_for("hold", "drill") == 6
    assert gesture_for("open", "kettle") is None
    assert tasks_for_tool("knife") == ["hold", "clamp"]


def test_checks_name_the_field():
    with pytest.raises(InputError, match=r"field 'task'.*got 'poke'"):
        check_task("poke")
    assert check_gesture_id("13") == 13
    for bad in (14, -1, "x", True):
        with pytest.raises(InputError, match="gesture id 0…13"):
            check_gesture_id(bad)
