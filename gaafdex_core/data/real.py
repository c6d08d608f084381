"""Real images annotated by looking (``data/real/annotations.json``): where each project tool
is in an image of ``../shared/real_adapt/``, and for each task FAH pairs with it the region
where the functional finger goes; read with every field checked, turned into dense GT the
way AGD20K makes it from points, drawn as a contact sheet.

The file (schema 1)::

    {"schema_version": 1, "about": "…",
     "images": [{"id": "ycbv_000002", "file": "real_adapt/ycbv_coco_masks/…/000002-color.png",
                 "source": "ycbv", "size": [640, 480], "provenance": "…",
                 "objects": [{"tool": "drill", "instance": "ycb_035_power_drill",
                              "box": [u0, v0, u1, v1],
                              "regions": {"press": [[u0, v0, u1, v1], …], "hold": [...]},
                              "note": "…"}],
                 "others": [{"name": "021_bleach_cleanser", "box": [u0, v0, u1, v1]}]}]}

``file`` is relative to the shared folder (``$GAAFDEX_SHARED``); the images are never copied
into the project. Boxes are pixels, end exclusive. ``regions`` covers exactly the tasks FAH
pairs with the tool (:func:`~gaafdex_core.taxonomy.tasks_for_tool`), each one or more boxes
inside the image. ``others`` are the image's objects that are not project tools (the
candidates an object choice must pass over). ``source`` names where the image comes from,
so that a source can be held out (:func:`leave_one_source_out`).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from gaafdex_core.errors import InputError
from gaafdex_core.io import read_json
from gaafdex_core.taxonomy import TOOLS, tasks_for_tool

SCHEMA_VERSION = 1
Box = tuple[int, int, int, int]
_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")



@dataclass(frozen=True)
class RealObject:
    """One annotated tool: its box, and per task the boxes where the functional finger goes."""

    tool: str
    box: Box
    regions: dict[str, list[Box]]
    instance: str | None = None
    note: str = ""


@dataclass(frozen=True)
class RealDepth:
    """An image's depth: a ``.npy`` of metres (H×W or H×W×1, ≤ 0 or non-finite: none), or a
    16-bit ``.png`` of ``depth_scale`` units per metre (0: none; a BOP dataset's millimetres:
    1000), and its camera (fx, fy, cx, cy, pixels)."""

    file: str
    intrinsics: tuple[float, float, float, float]
    depth_scale: float | None = None


@dataclass(frozen=True)
class RealFile:
    """An image of the shared folder that a project data file labels: its id, its file
    (relative to the shared folder), where it comes from, its size (w, h)."""

    id: str
    file: str
    source: str
    size: tuple[int, int]  # width, height
    provenance: str

    def path(self, shared: str | Path) -> Path:
        """The image file under the shared folder."""
        return Path(shared) / self.file


@dataclass(frozen=True)
class RealImage(RealFile):
    """One annotated image: where it is, where it comes from, its tools and other objects."""

    objects: list[RealObject]
    others: list[tuple[str, Box]] = field(default_factory=list)
    depth: RealDepth | None = None


def _box(value: Any, size: tuple[int, int], source: str, name: str) -> Box:
    w, h = size
    ok = (isinstance(value, list) and len(value) == 4
          and all(isinstance(x, int) and not isinstance(x, bool) for x in value))
    if not ok or not (0 <= value[0] < value[2] <= w and 0 <= value[1] < value[3] <= h):
        raise InputError(source, name, f"a box [u0, v0, u1, v1] of integers inside the {w}×{h} "
                         "image (0 ≤ u0 < u1 ≤ width, 0 ≤ v0 < v1 ≤ height)", value)
    return (value[0], value[1], value[2], value[3])


def _text(obj: dict[str, Any], key: str, source: str, name: str, *, required: bool = True
          ) -> str:
    value = obj.get(key)
    if value is None and not required:
        return ""
    if not isinstance(value, str) or not value.strip():
        raise InputError(source, f"{name}.{key}", "a non-empty text", value)
    return value


def _object(obj: Any, size: tuple[int, int], source: str, name: str) -> RealObject:
    if not isinstance(obj, dict):
        raise InputError(source, name, "an object {tool, box, regions}", obj)
    unknown = sorted(set(obj) - {"tool", "instance", "box", "regions", "note"})
    if unknown:
        raise InputError(source, f"{name}.{unknown[0]}", "only tool, instance, box, regions, "
                         "note", unknown[0])
    tool = obj.get("tool")
    if tool not in TOOLS:
        raise InputError(source, f"{name}.tool", f"one of {', '.join(TOOLS)}", tool)
    box = _box(obj.get("box"), size, source, f"{name}.box")
    regions = obj.get("regions")
    tasks = tasks_for_tool(tool)
    if not isinstance(regions, dict) or sorted(regions) != sorted(tasks):
        raise InputError(source, f"{name}.regions", f"one entry for each task FAH pairs with "
                         f"{tool} ({', '.join(tasks)})",
                         sorted(regions) if isinstance(regions, dict) else regions)
    out: dict[str, list[Box]] = {}
    for task in tasks:
        boxes = regions[task]
        if not isinstance(boxes, list) or not boxes:
            raise InputError(source, f"{name}.regions.{task}", "a list of one or more boxes",
                             boxes)
        out[task] = [_box(b, size, source, f"{name}.regions.{task}[{i}]")
                     for i, b in enumerate(boxes)]
    instance = obj.get("instance")
    if instance is not None and not isinstance(instance, str):
        raise InputError(source, f"{name}.instance", "a text naming the object instance",
                         instance)
    return RealObject(tool, box, out, instance, _text(obj, "note", source, name,
                                                      required=False))


def entry_head(obj: Any, keys: Sequence[str], source: str, name: str
               ) -> tuple[str, str, tuple[int, int]]:
    """An entry's checked ``id``, ``file`` (inside the shared folder) and ``size`` (w, h),
    the entry an object of only ``keys``."""
    if not isinstance(obj, dict):
        raise InputError(source, name, f"an object {{{', '.join(keys[:5])}, …}}", obj)
    unknown = sorted(set(obj) - set(keys))
    if unknown:
        raise InputError(source, f"{name}.{unknown[0]}", f"only {', '.join(keys)}",
                         unknown[0])
    rid = obj.get("id")
    if not isinstance(rid, str) or not _ID.match(rid):
        raise InputError(source, f"{name}.id", "letters, digits, '.', '_', '-' (≤ 128)", rid)
    file = _text(obj, "file", source, name)
    if Path(file).is_absolute() or ".." in Path(file).parts:
        raise InputError(source, f"{name}.file", "a path inside the shared folder", file)
    size = obj.get("size")
    if not (isinstance(size, list) and len(size) == 2 and all(
            isinstance(x, int) and not isinstance(x, bool) and 0 < x <= 100_000 for x in size)):
        raise InputError(source, f"{name}.size", "[width, height] in pixels", size)
    return rid, file, (size[0], size[1])


def _image(obj: Any, source: str, name: str) -> RealImage:
    rid, file, wh = entry_head(obj, ("id", "file", "source", "size", "objects", "provenance",
                                     "others", "depth"), source, name)
    objects = obj.get("objects")
    if not isinstance(objects, list) or not objects:
        raise InputError(source, f"{name}.objects", "a list of one or more tools", objects)
    tools = [_object(o, wh, source, f"{name}.objects[{i}]") for i, o in enumerate(objects)]
    others_raw = obj.get("others", [])
    if not isinstance(others_raw, list):
        raise InputError(source, f"{name}.others", "a list of {name, box}", others_raw)
    others = []
    for i, o in enumerate(others_raw):
        where = f"{name}.others[{i}]"
        if not isinstance(o, dict) or set(o) != {"name", "box"}:
            raise InputError(source, where, "an object {name, box}", o)
        others.append((_text(o, "name", source, where), _box(o["box"], wh, source,
                                                              f"{where}.box")))
    return RealImage(rid, file, _text(obj, "source", source, name), wh,
                     _text(obj, "provenance", source, name), tools, others,
                     _depth(obj.get("depth"), source, f"{name}.depth"))


def _depth(value: Any, source: str, name: str) -> RealDepth | None:
    if value is None:
        return None
    if not isinstance(value, dict) or not ({"file", "intrinsics"} <= set(value)
                                           <= {"file", "intrinsics", "depth_scale"}):
        raise InputError(source, name, "an object {file, intrinsics[, depth_scale]}", value)
    file = value["file"]
    if not (isinstance(file, str) and file.endswith((".npy", ".png"))
            and not Path(file).is_absolute() and ".." not in Path(file).parts):
        raise InputError(source, f"{name}.file", "a .npy of metres or a 16-bit .png inside "
                         "the shared folder", file)
    scale = value.get("depth_scale")
    number = (isinstance(scale, (int, float)) and not isinstance(scale, bool)
              and 0 < scale < 1e6)
    if file.endswith(".png") != (scale is not None) or (scale is not None and not number):
        raise InputError(source, f"{name}.depth_scale", "units per metre (a number > 0) for a "
                         ".png, none for a .npy of metres", scale)
    k = value["intrinsics"]
    if not (isinstance(k, list) and len(k) == 4 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and 0 < x < 1e6
            for x in k)):
        raise InputError(source, f"{name}.intrinsics", "[fx, fy, cx, cy] in pixels", k)
    return RealDepth(file, (float(k[0]), float(k[1]), float(k[2]), float(k[3])),
                     None if scale is None else float(scale))


T = TypeVar("T", bound=RealFile)


def read_entries(path: Path, key: str, what: str, parse: Callable[[Any, str, str], T]
                 ) -> list[T]:
    """The ``key`` list of a schema-1 file, each entry parsed by ``parse(obj, source, name)``
    and its ``id`` used once (an :class:`InputError` naming the file and the field)."""
    doc = read_json(path)
    if not isinstance(doc, dict) or doc.get("schema_version") != SCHEMA_VERSION:
        got = doc.get("schema_version") if isinstance(doc, dict) else type(doc).__name__
        raise InputError(path, "schema_version", str(SCHEMA_VERSION), got)
    entries = doc.get(key)
    if not isinstance(entries, list) or not entries:
        raise InputError(path, key, f"a list of {what}", entries)
    out = [parse(e, str(path), f"{key}[{i}]") for i, e in enumerate(entries)]
    seen: dict[str, int] = {}
    for i, e in enumerate(out):
        eid = e.id
        if eid in seen:
            raise InputError(path, f"{key}[{i}].id", f"an id not used before ({key}"
                             f"[{seen[eid]}] has it)", eid)
        seen[eid] = i
    return out


def check_files(path: Path, key: str, entries: Sequence[RealFile], shared: str | Path
                ) -> None:
    """Every entry's image is under ``shared`` at its ``size`` (read from its header)."""
    from gaafdex_core.io import image_size

    for i, e in enumerate(entries):
        file = e.path(shared)
        if not file.is_file():
            raise InputError(path, f"{key}[{i}].file", f"an image under {shared}", e.file)
        if image_size(file) != e.size:
            raise InputError(path, f"{key}[{i}].size", f"the image's size "
                             f"{image_size(file)}", list(e.size))


def load_real_annotations(path: str | Path, shared: str | Path | None = None
                          ) -> list[RealImage]:
    """The annotated images of a file, every field checked (an :class:`InputError` naming the
    file and the field otherwise); with ``shared``, every image must exist there and be of
    its ``size`` (read from its header)."""
    path = Path(path)
    out = read_entries(path, "images", "annotated images", _image)
    if shared is not None:
        check_files(path, "images", out, shared)
        for i, im in enumerate(out):
            if im.depth is not None and not (Path(shared) / im.depth.file).is_file():
                raise InputError(path, f"images[{i}].depth.file", f"a file under {shared}",
                                 im.depth.file)
    return out


def region_mask(boxes: Sequence[Box], size: tuple[int, int]) -> np.ndarray:
    """The H×W mask of a region's boxes."""
    w, h = size
    mask = np.zeros((h, w), dtype=bool)
    for u0, v0, u1, v1 in boxes:
        mask[v0:v1, u0:u1] = True
    return mask


def dense_gt(boxes: Sequence[Box], size: tuple[int, int], *, step_frac: float = 0.25
             ) -> np.ndarray:
    """Dense GT for KLD/SIM/NSS the way AGD20K makes it from annotated points: points on a grid
    over each box (``step_frac`` of its shorter side apart, at least 3 px), a Gaussian blob
    of σ = the grid step at each, summed and scaled to a maximum of 1 (H×W float32)."""
    w, h = size
    yy, xx = np.mgrid[0:h, 0:w]
    out = np.zeros((h, w), dtype=np.float64)
    for u0, v0, u1, v1 in boxes:
        step = max(3.0, step_frac * min(u1 - u0, v1 - v0))
        for u in np.arange(u0 + step / 2, u1, step):
            for v in np.arange(v0 + step / 2, v1, step):
                out += np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * step ** 2))
    return (out / out.max()).astype(np.float32)


def cases(images: Sequence[RealImage]) -> Iterator[tuple[RealImage, RealObject, str]]:
    """Every (image, tool, task) the annotations hold, in file order."""
    for im in images:
        for obj in im.objects:
            for task in obj.regions:
                yield im, obj, task


def leave_one_source_out(images: Sequence[RealImage]
                         ) -> dict[str, tuple[list[RealImage], list[RealImage]]]:
    """Per source: (the images of every other source, to train on; the source's, to score)."""
    sources = sorted({im.source for im in images})
    return {s: ([im for im in images if im.source != s], [im for im in images if im.source == s])
            for s in sources}


TASK_COLOURS = {"hold": (40, 200, 60), "press": (230, 40, 40), "click": (250, 160, 20),
                "clamp": (190, 60, 220), "grip": (30, 160, 230), "open": (240, 230, 40)}


def draw_annotations(rgb: np.ndarray, image: RealImage) -> np.ndarray:
    """The image with each tool's box (white, its name), its regions (a colour per task,
    the task named) and the other objects' boxes (grey)."""
    import cv2

    out = np.ascontiguousarray(rgb.copy())
    for _, (u0, v0, u1, v1) in image.others:
        cv2.rectangle(out, (u0, v0), (u1 - 1, v1 - 1), (150, 150, 150), 1)
    for obj in image.objects:
        u0, v0, u1, v1 = obj.box
        cv2.rectangle(out, (u0, v0), (u1 - 1, v1 - 1), (255, 255, 255), 2)
        cv2.putText(out, obj.tool, (u0 + 2, max(12, v0 - 4)), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (255, 255, 255), 1)
        for task, boxes in obj.regions.items():
            colour = TASK_COLOURS[task]
            for a, b, c, d in boxes:
                layer = out.copy()
                cv2.rectangle(layer, (a, b), (c - 1, d - 1), colour, -1)
                out = cv2.addWeighted(layer, 0.35, out, 0.65, 0)
                cv2.rectangle(out, (a, b), (c - 1, d - 1), colour, 2)
            a, b = boxes[0][:2]
            cv2.putText(out, task, (a + 2, b + 13), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1)
    return out


def contact_sheet(images: Sequence[RealImage], shared: str | Path, *, columns: int = 4,
                  tile: int = 320) -> np.ndarray:
    """Every annotated image drawn (:func:`draw_annotations`), ``tile`` px wide, its id below
    it, ``columns`` a row (H×W×3 uint8 RGB)."""
    import cv2

    from gaafdex_core.io import read_color

    tiles = []
    for im in images:
        drawn = draw_annotations(read_color(im.path(shared), expect_size=im.size), im)
        h = round(drawn.shape[0] * tile / drawn.shape[1])
        t = cv2.resize(drawn, (tile, h), interpolation=cv2.INTER_AREA)
        label = np.full((18, tile, 3), 30, np.uint8)
        cv2.putText(label, f"{im.id} ({im.source})", (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (255, 255, 255), 1)
        tiles.append(np.vstack([t, label]))
    height = max(t.shape[0] for t in tiles)
    tiles = [np.vstack([t, np.zeros((height - t.shape[0], tile, 3), np.uint8)]) for t in tiles]
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    return np.vstack([np.hstack(tiles[i:i + columns]) for i in range(0, len(tiles), columns)])


def labelled_crops(images: Sequence[RealImage], shared: str | Path) -> list[Any]:
    """Every annotated tool × task as a :class:`~gaafdex_core.export.LabelledCrop`: the tool's
    crop as the model sees it (:func:`~gaafdex_core.objects.crop_box` of its box), the dense GT
    of the task's region cut to it, and the pair's gesture — what an operator correcting the
    model on this image would have exported (``gaafdex real corrections``)."""
    from gaafdex_core.capture.rgbd import safe_capture_id
    from gaafdex_core.export import LabelledCrop
    from gaafdex_core.io import read_color
    from gaafdex_core.objects import crop_box, crop_image, crop_map
    from gaafdex_core.taxonomy import gesture_for

    out = []
    for im in images:
        rgb = read_color(im.path(shared), expect_size=im.size)
        for k, obj in enumerate(im.objects):
            crop = crop_box(obj.box)
            image = crop_image(rgb, crop)
            u0, v0, u1, v1 = obj.box
            inside = (u0 - crop[0], v0 - crop[1], u1 - crop[0], v1 - crop[1])
            for task, region in obj.regions.items():
                gesture = gesture_for(task, obj.tool)
                assert gesture is not None  # the reader checked the pair
                out.append(LabelledCrop(
                    safe_capture_id(f"{im.id}_{k}"), task, obj.tool, gesture, image,
                    crop_map(dense_gt(region, im.size), crop), crop, inside,
                    source=f"{im.file} ({im.source})", labelled_by="real annotation"))
    return out


def real_memory(images: Sequence[RealImage], shared: str | Path, backbone: Any,
                backbone_name: str, *, synthetic: Sequence[Any] = (), device: str = "cpu"
                ) -> Any:
    """The part memory (:func:`~gaafdex_core.model.part_memory.build_part_memory`) of the
    images' annotations (:func:`labelled_crops`) and the ``synthetic`` labelled crops
    (:func:`~gaafdex_core.data.synth.part_crops.synthetic_part_crops`), their sources
    recorded."""
    from gaafdex_core.model.part_memory import build_part_memory

    sources = [im.source for im in images] + (["synthetic"] if synthetic else [])
    return build_part_memory(backbone, backbone_name,
                             labelled_crops(images, shared) + list(synthetic),
                             sources=sources, device=device)
