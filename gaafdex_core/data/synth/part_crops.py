"""Labelled synthetic crops of every synthetic task–tool pair: the part memory's synthetic
exemplars (ours, ``gaafdex real memory --synthetic S``; docs/real.md).

Each is a cluttered, real-look scene of the pair (:func:`render_scene_sample`, scene k of
pair i drawn from ``(seed, i, k)``), cut as prediction cuts an object
(:func:`~gaafdex_core.objects.crop_box` of the tool's mask box, the default margin and
aspect), its GT heatmap of the task as the part and the mask box as the object's box — what
:func:`~gaafdex_core.model.part_memory.build_part_memory` reads of a real annotation.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gaafdex_core.export import LabelledCrop

#: the scenes' seed (the rule's run, docs/real.md)
SEED = 7171
#: the crops of each pair that the shipped memory holds (``--synthetic 4``, docs/real.md)
SHIPPED_PER_PAIR = 4


def synthetic_part_crops(per_pair: int, *, seed: int = SEED, clutter: tuple[int, int] = (2, 6),
                         look: str = "real", scans: Sequence[str] = (),
                         pairs: Sequence[tuple[str, str]] | None = None) -> list[LabelledCrop]:
    """``per_pair`` labelled crops of each synthetic (task, tool) pair (of ``pairs`` only,
    if given; ``scans``: scanned tools' YAML files, drawn at their ``fraction``); a scene
    whose tool or part is out of sight is skipped."""
    from gaafdex_core.data.synth.dataset import SYNTH_PAIRS
    from gaafdex_core.data.synth.render_samples import render_scene_sample
    from gaafdex_core.objects import crop_box, crop_image, crop_map
    from gaafdex_core.taxonomy import gesture_for

    out = []
    for i, (task, tool) in enumerate(SYNTH_PAIRS):
        if pairs is not None and (task, tool) not in pairs:
            continue
        for k in range(per_pair):
            rng = np.random.default_rng([seed, i, k])
            capture, ego = render_scene_sample(tool, (task,), rng, f"{tool}_{task}_{k}",
                                               clutter=clutter, look=look,
                                               scans=tuple(scans))
            gt = ego.heatmaps[task]
            ys, xs = np.nonzero(ego.tool_mask)
            gesture = gesture_for(task, tool)
            if not len(xs) or gt.max() <= 0 or gesture is None:
                continue
            box = (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1)
            crop = crop_box(box)
            inside = (box[0] - crop[0], box[1] - crop[1], box[2] - crop[0], box[3] - crop[1])
            out.append(LabelledCrop(f"synthetic_{tool}_{task}_{k}", task, tool, gesture,
                                    crop_image(capture.color, crop), crop_map(gt, crop), crop,
                                    inside, source=f"synthetic (seed {seed})",
                                    labelled_by="synthetic GT"))
    return out
