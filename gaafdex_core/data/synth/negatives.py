"""Negative crops: what prediction sees of the object candidates of synthetic cluttered scenes
that are not the tool (a box, a can, a fruit, a cut-off piece of the table's clutter).

Prediction with no object named scores every candidate's crop for the task and takes the best
(:class:`~gaafdex_core.predict.Predictor`); the heads were trained on images that each show a
tool, so a crop of a box still gets a confident task probability. These crops are the
outlier-exposure set (Hendrycks et al., "Deep Anomaly Detection with Outlier Exposure",
ICLR 2019) that ``gaafdex train --negatives`` pushes towards no task. Each crop is taken as
prediction takes it (:func:`~gaafdex_core.objects.crop_box`, the default margin and aspect)
from a candidate of :func:`~gaafdex_core.objects.find_objects` that holds no tool: at most
``max_tool_fraction`` of its mask on the pixels of the scene's tool or of another tool among
the clutter.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.errors import InputError
from gaafdex_core.io import read_json, write_image, write_json

#: The file beside the crops that says where each came from.
MANIFEST = "negatives.json"


def negative_crops(seed: int, *, clutter: tuple[int, int] = (2, 6), look: str = "real",
                   max_tool_fraction: float = 0.01
                   ) -> Iterator[tuple[np.ndarray, dict[str, Any]]]:
    """Crops of non-tool candidates, scene after scene (the task–tool pairs in turn, scene k
    drawn from ``(seed, k)``), without end; each with where it came from."""
    from gaafdex_core.data.synth.dataset import SYNTH_PAIRS  # the renderer: not for reading
    from gaafdex_core.data.synth.render_samples import render_scene_sample
    from gaafdex_core.objects import crop_box, crop_image, find_objects

    k = 0
    while True:
        task, tool = SYNTH_PAIRS[k % len(SYNTH_PAIRS)]
        rng = np.random.default_rng([seed, k])
        capture, ego = render_scene_sample(tool, (task,), rng, f"negatives_{k}",
                                           clutter=clutter, look=look)
        tools = ego.tool_mask | ego.clutter_tool_mask
        for obj in find_objects(capture).objects:
            on_tool = float(tools[obj.mask].mean())
            if on_tool > max_tool_fraction:
                continue
            crop = crop_box(obj.box)
            yield crop_image(capture.color, crop), {
                "scene": k, "tool": tool, "task": task, "object_id": obj.id,
                "box": list(obj.box), "crop": list(crop), "on_tool": on_tool}
        k += 1


def generate_negatives(out: Path, *, count: int, seed: int, clutter: tuple[int, int] = (2, 6),
                       look: str = "real", progress: bool = True) -> dict[str, Any]:
    """Write ``count`` negative crops to ``out`` (``neg_00000.jpg`` …) and their manifest."""
    if isinstance(count, bool) or not isinstance(count, int) or count <= 0:
        raise InputError(None, "count", "a positive number of crops", count)
    out.mkdir(parents=True, exist_ok=True)
    items: list[dict[str, Any]] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=count, desc="synth negatives", unit="img")
    for image, info in negative_crops(seed, clutter=clutter, look=look):
        if len(items) == count:
            break
        name = f"neg_{len(items):05d}.jpg"
        write_image(out / name, image)
        items.append({"file": name, **info})
        if bar is not None:
            bar.update()
    if bar is not None:
        bar.close()
    manifest = {"seed": seed, "clutter": list(clutter), "look": look,
                "scenes": items[-1]["scene"] + 1 if items else 0, "crops": items}
    write_json(out / MANIFEST, manifest)
    return manifest


def negative_images(folder: str | Path) -> list[Path]:
    """The crops of a negatives folder (its manifest's files, in order)."""
    root = Path(folder)
    data = read_json(root / MANIFEST)
    crops = data.get("crops") if isinstance(data, dict) else None
    if not isinstance(crops, list) or not crops:
        raise InputError(root / MANIFEST, "crops", "a non-empty list of negative crops",
                         type(crops).__name__ if not isinstance(crops, list) else "[]")
    paths = []
    for i, c in enumerate(crops):
        name = c.get("file") if isinstance(c, dict) else None
        if not isinstance(name, str) or "/" in name or "\\" in name or name.startswith("."):
            raise InputError(root / MANIFEST, f"crops[{i}].file", "a file name in the folder",
                             name)
        if not (root / name).is_file():
            raise InputError(root / name, None, "the negative crop the manifest names",
                             "no such file")
        paths.append(root / name)
    return paths
