"""The FAH label tables: 6 tasks, 18 tools, the 23 task–tool pairs and their coarse gesture ids."""

from __future__ import annotations

from gaafdex_core.errors import InputError

TASKS: tuple[str, ...] = ("hold", "press", "click", "clamp", "grip", "open")

TOOLS: tuple[str, ...] = (
    "screwdriver", "plug", "kettle", "hammer", "spraybottle", "stapler", "flashlight", "bottle",
    "cup", "mouse", "knife", "pliers", "spatula", "scissors", "doorhandle", "lightswitch",
    "drill", "valve",
)

#: (task, tool) -> coarse gesture id (0–13), as published with GAAF-Dex.
PAIR_GESTURE: dict[tuple[str, str], int] = {
    ("hold", "screwdriver"): 1, ("hold", "hammer"): 1, ("hold", "spatula"): 1,
    ("hold", "bottle"): 6, ("hold", "drill"): 6, ("hold", "cup"): 6,
    ("hold", "kettle"): 7, ("hold", "flashlight"): 7,
    ("hold", "doorhandle"): 8, ("hold", "knife"): 10,
    ("press", "spraybottle"): 0, ("press", "drill"): 0, ("press", "stapler"): 3,
    ("click", "flashlight"): 2, ("click", "kettle"): 9, ("click", "mouse"): 9,
    ("click", "lightswitch"): 9,
    ("clamp", "plug"): 4, ("clamp", "knife"): 5,
    ("grip", "scissors"): 12, ("grip", "pliers"): 13,
    ("open", "bottle"): 11, ("open", "valve"): 11,
}

NUM_GESTURES = 14


def check_task(task: str, *, source: str | None = None, field: str = "task") -> str:
    """Return ``task`` if it is one of :data:`TASKS`, else raise :class:`InputError`."""
    if task not in TASKS:
        raise InputError(source, field, f"one of {', '.join(TASKS)}", task)
    return task


def check_tool(tool: str, *, source: str | None = None, field: str = "tool") -> str:
    """Return ``tool`` if it is one of :data:`TOOLS`, else raise :class:`InputError`."""
    if tool not in TOOLS:
        raise InputError(source, field, f"one of {', '.join(TOOLS)}", tool)
    return tool


def check_gesture_id(gesture_id: object, *, source: str | None = None,
                     field: str = "gesture") -> int:
    """Return ``gesture_id`` as an int in 0…13, else raise :class:`InputError`."""
    if isinstance(gesture_id, bool) or not isinstance(gesture_id, int):
        try:
            value = int(str(gesture_id))
        except ValueError:
            raise InputError(source, field, f"a gesture id 0…{NUM_GESTURES - 1}",
                             gesture_id) from None
    else:
        value = gesture_id
    if not 0 <= value < NUM_GESTURES:
        raise InputError(source, field, f"a gesture id 0…{NUM_GESTURES - 1}", gesture_id)
    return value


def tasks_for_tool(tool: str) -> list[str]:
    """The tasks FAH pairs with ``tool``, in :data:`TASKS` order."""
    return [task for task in TASKS if (task, tool) in PAIR_GESTURE]


def tools_for_task(task: str) -> list[str]:
    """The tools FAH pairs with ``task``, in :data:`TOOLS` order."""
    return [tool for tool in TOOLS if (task, tool) in PAIR_GESTURE]


#: where a proposal's gesture comes from when no tool is named: the heads' likeliest (the
#: paper's) or FAH's for the task and the tool classifier's likeliest tool of it (ours;
#: ``Predictor(gesture_from=)``, ``--gesture-from``)
GESTURE_FROM = ("heads", "tool")


def gesture_for(task: str, tool: str) -> int | None:
    """The published gesture id of a task–tool pair, or None when FAH has no such pair."""
    return PAIR_GESTURE.get((task, tool))
