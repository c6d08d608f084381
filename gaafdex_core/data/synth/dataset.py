"""Writers of the synthetic data: an FAH/AGD20K-layout dataset, RGB-D sample scenes, and a
contact sheet for a person to check them.

Layout (DESIGN.md §4)::

    <root>/Seen/trainset/exocentric/<task>/<tool>/<tool>_NNNNNN.jpg (+ .landmarks.json)
    <root>/Seen/trainset/egocentric/<task>/<tool>/<tool>_NNNNNN.jpg
    <root>/Seen/testset/egocentric/<task>/<tool>/<tool>_NNNNNN.jpg
    <root>/Seen/testset/GT/<task>/<tool>/<tool>_NNNNNN.png
    <root>/synth.json                       what was generated, from which seed

Each image has its own random stream, seeded by (seed, split, pair, index), so the output is
the same for a seed whatever the number of worker processes, and a subset of pairs gives the
same images as the full set.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from gaafdex_core.capture import save_capture
from gaafdex_core.data.fah import EGO_DIR, EXO_DIR, GT_DIR, TEST_DIR
from gaafdex_core.data.synth.tools import SYNTH_PAIRS, Scans
from gaafdex_core.errors import InputError
from gaafdex_core.geometry import project_points, transform_point
from gaafdex_core.io import read_color, read_heatmap, write_heatmap, write_image, write_json
from gaafdex_core.render import blend_heat

SPLITS = ("exocentric", "egocentric", "test")
_SPLIT_CODE = {"exocentric": 1, "egocentric": 2, "test": 3, "scene": 4}
JPEG_QUALITY = 92
GENERATOR_VERSION = 1

#: The synthetic test split's seed: the headline numbers (docs/model_eval.md), reported only
TEST_SEED = 777
#: The seed of the split that chooses between runs (a ship rule, an ablation's pick): never
#: the headline test, so that what is reported was not chosen on
SELECTION_SEED = 787

#: The bundled sample scenes: tool and tasks of each (all 6 tasks, 10 tools).
SCENES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("drill", ("press", "hold")),
    ("spraybottle", ("press",)),
    ("kettle", ("click", "hold")),
    ("flashlight", ("click", "hold")),
    ("bottle", ("open", "hold")),
    ("knife", ("clamp", "hold")),
    ("scissors", ("grip",)),
    ("mouse", ("click",)),
    ("cup", ("hold",)),
    ("lightswitch", ("click",)),
)

#: MediaPipe's hand skeleton, for drawing landmarks.
HAND_CONNECTIONS = ((0, 1), (1, 2), (2, 3), (3, 4), (0, 5), (5, 6), (6, 7), (7, 8), (5, 9),
                    (9, 10), (10, 11), (11, 12), (9, 13), (13, 14), (14, 15), (15, 16),
                    (13, 17), (0, 17), (17, 18), (18, 19), (19, 20))


@dataclass(frozen=True)
class Item:
    """One image to generate."""

    split: str
    task: str
    tool: str
    index: int

    @property
    def stem(self) -> str:
        return f"{self.tool}_{self.index:06d}"

    def rng(self, seed: int) -> np.random.Generator:
        pair = SYNTH_PAIRS.index((self.task, self.tool))
        return np.random.default_rng([seed, _SPLIT_CODE[self.split], pair, self.index])


def parse_pairs(specs: Sequence[str] | None) -> tuple[tuple[str, str], ...]:
    """Pairs from ``task/tool`` strings (None: every pair our tools cover)."""
    if not specs:
        return SYNTH_PAIRS
    pairs = []
    for spec in specs:
        task, _, tool = spec.partition("/")
        if (task, tool) not in SYNTH_PAIRS:
            raise InputError(None, "--pairs", "task/tool pairs from: " +
                             ", ".join(f"{t}/{o}" for t, o in SYNTH_PAIRS), spec)
        pairs.append((task, tool))
    return tuple(pairs)


def dataset_items(per_pair: int, pairs: Sequence[tuple[str, str]],
                  splits: Sequence[str] = SPLITS) -> list[Item]:
    """``per_pair`` exocentric and egocentric training images and ⌈per_pair/2⌉ test images
    for each pair (of the ``splits`` asked for)."""
    counts = {"exocentric": per_pair, "egocentric": per_pair,
              "test": max(1, (per_pair + 1) // 2)}
    return [Item(split, task, tool, i) for task, tool in pairs for split in SPLITS
            if split in splits for i in range(counts[split])]


def landmarks_record(sample: Any) -> dict[str, Any]:
    """The ``<stem>.landmarks.json`` content of an exocentric sample."""
    p = sample.placement
    T_cw = np.linalg.inv(sample.T_world_camera)
    contact_cam = transform_point(T_cw, p.contact_world)

    contact_px = project_points(contact_cam[None], sample.intrinsics)[0]
    return {
        "format": "mediapipe_hand_21",
        "handedness": "Right",
        "image_size": [sample.intrinsics.width, sample.intrinsics.height],
        "landmarks_px": np.round(sample.landmarks_px, 2).tolist(),
        "synthetic": {
            "functional_finger": p.finger,
            "gesture_id": p.gesture_id,
            "contact_px": np.round(contact_px, 2).tolist(),
            "penetration_m": round(p.penetration_m, 5),
            "standoff_m": round(p.standoff_m, 5),
        },
    }


def write_item(root: Path, seed: int, item: Item, clutter: tuple[int, int] = (0, 0),
               scans: tuple[str, ...] = (), look: str = "plain",
               exo_max_hidden: float | None = None) -> Item:
    """Render one item and write its files under ``root`` (``clutter``: the egocentric and
    test images' distractors, :func:`~gaafdex_core.data.synth.render_samples.render_ego`;
    ``scans``: scanned tools' YAML files, :func:`~gaafdex_core.data.synth.tools.make_tool`;
    ``look``: :mod:`gaafdex_core.data.synth.look`; ``exo_max_hidden``: the exocentric
    views' ``max_hidden``, :func:`~gaafdex_core.data.synth.render_samples.render_exo`)."""
    from gaafdex_core.data.synth.render_samples import render_ego, render_exo

    rng = item.rng(seed)
    if item.split == "exocentric":
        sample = render_exo(item.tool, item.task, rng, scans=scans, look=look,
                            max_hidden=exo_max_hidden)
        folder = root / EXO_DIR / item.task / item.tool
        write_image(folder / f"{item.stem}.jpg", sample.image, quality=JPEG_QUALITY)
        write_json(folder / f"{item.stem}.landmarks.json", landmarks_record(sample))
    elif item.split == "egocentric":
        ego = render_ego(item.tool, rng, clutter=clutter, scans=scans, look=look)
        write_image(root / EGO_DIR / item.task / item.tool / f"{item.stem}.jpg", ego.image,
                    quality=JPEG_QUALITY)
    else:
        ego = render_ego(item.tool, rng, task=item.task, clutter=clutter, scans=scans,
                         look=look)
        write_image(root / TEST_DIR / item.task / item.tool / f"{item.stem}.jpg", ego.image,
                    quality=JPEG_QUALITY)
        write_heatmap(root / GT_DIR / item.task / item.tool / f"{item.stem}.png",
                      ego.heatmaps[item.task])
    return item


def _write_item_args(args: tuple[Path, int, Item, tuple[int, int], tuple[str, ...], str,
                                 float | None]) -> Item:
    return write_item(*args)


def default_workers() -> int:
    """The generator's processes when none are asked for: up to 2."""
    return min(2, os.cpu_count() or 1)


def check_render_options(clutter: tuple[int, int], look: str,
                         scans: Sequence[str | Path] | None) -> tuple[str, ...]:
    """``clutter``, ``look`` and ``scans`` checked before any image is rendered (an
    :class:`InputError` naming the option); the scans' YAML files as resolved paths."""
    lo, hi = clutter
    if not (isinstance(lo, int) and isinstance(hi, int) and 0 <= lo <= hi <= 12):
        raise InputError(None, "--clutter", "LO HI with 0 ≤ LO ≤ HI ≤ 12", list(clutter))
    from gaafdex_core.data.synth.look import check_look
    from gaafdex_core.data.synth.scanned import load_scan

    check_look(look)
    scan_files = tuple(str(Path(p).resolve()) for p in scans or ())
    for path in scan_files:  # read (and checked) once here, before any image
        load_scan(path)
    return scan_files


def generate_dataset(out: Path, *, per_pair: int, seed: int,
                     pairs: Sequence[tuple[str, str]] = SYNTH_PAIRS,
                     splits: Sequence[str] = SPLITS, workers: int | None = None,
                     progress: bool = True, clutter: tuple[int, int] = (0, 0),
                     scans: Sequence[str | Path] = (), look: str = "plain",
                     exo_max_hidden: float | None = None) -> dict[str, Any]:
    """Write a synthetic FAH-layout dataset; returns (and writes) its manifest. ``clutter``
    (lo, hi): other objects around the tool in the egocentric and test images ((0, 0):
    none, the images as generated before clutter existed); ``exo_max_hidden``: see
    :func:`write_item` (None: the exocentric views as before)."""
    if per_pair < 1:
        raise InputError(None, "--per-pair", "a positive number of images per pair", per_pair)
    scan_files = check_render_options(clutter, look, scans)
    lo, hi = clutter
    if exo_max_hidden is not None and not 0.0 <= exo_max_hidden <= 1.0:
        raise InputError(None, "--exo-max-hidden", "a share in [0, 1]", exo_max_hidden)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    unknown = sorted(set(splits) - set(SPLITS))
    if unknown:
        raise InputError(None, "--splits", f"some of {', '.join(SPLITS)}", unknown[0])
    items = dataset_items(per_pair, pairs, splits)
    workers = workers or default_workers()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(items), unit="img", desc="synth dataset")
    if workers <= 1:
        for item in items:
            write_item(out, seed, item, clutter, scan_files, look, exo_max_hidden)
            if bar is not None:
                bar.update()
    else:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
            jobs = [(out, seed, it, clutter, scan_files, look, exo_max_hidden)
                    for it in items]
            for _ in pool.map(_write_item_args, jobs, chunksize=4):
                if bar is not None:
                    bar.update()
    if bar is not None:
        bar.close()
    counts = {split: sum(1 for it in items if it.split == split) for split in SPLITS}
    manifest = {"generator_version": GENERATOR_VERSION, "seed": seed, "per_pair": per_pair,
                "pairs": [list(p) for p in pairs], "counts": counts, "clutter": [lo, hi],
                "scans": list(scan_files), "look": look, "exo_max_hidden": exo_max_hidden,
                "images": len(items)}
    write_json(out / "synth.json", manifest)
    return manifest


# ---------------------------------------------------------------------------- scenes


def scene_id(tool: str, tasks: Sequence[str]) -> str:
    """Folder name of a sample scene."""
    return "_".join([tool, *tasks])


def tool_scenes(tools: Sequence[str]) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """Scenes of these synthetic tools, each with all its synthetic tasks (SYNTH_PAIRS'
    order), for :func:`generate_scenes`; an unknown tool is an :class:`InputError`."""
    synth_tools = list(dict.fromkeys(tool for _, tool in SYNTH_PAIRS))
    for tool in tools:
        if tool not in synth_tools:
            raise InputError(None, "--tools", f"synthetic tools ({', '.join(synth_tools)})",
                             tool)
    return tuple((tool, tuple(t for t, o in SYNTH_PAIRS if o == tool)) for tool in tools)


def generate_scenes(out: Path, *, seed: int = 0,
                    scenes: Sequence[tuple[str, tuple[str, ...]]] = SCENES,
                    repeats: int = 1, clutter: tuple[int, int] = (0, 0),
                    look: str = "plain", scans: Scans = None) -> list[Path]:
    """Write RGB-D capture folders (DESIGN.md §4) with a ``gt_<task>.png`` per task;
    ``repeats`` > 1 renders each scene that many times (ids suffixed ``_00``, ``_01``, …);
    ``clutter``, ``look`` and ``scans`` as in :func:`render_scene` (the defaults: the
    sample scenes)."""
    from gaafdex_core.data.synth.render_samples import render_scene

    scan_files = check_render_options(clutter, look, scans)
    out = Path(out)
    folders = []
    for i, (tool, tasks) in enumerate(scenes):
        for k in range(repeats):
            key = [seed, _SPLIT_CODE["scene"], i] + ([k] if repeats > 1 else [])
            name = scene_id(tool, tasks) + (f"_{k:02d}" if repeats > 1 else "")
            capture, heatmaps = render_scene(tool, tasks, np.random.default_rng(key), name,
                                             clutter=clutter, look=look,
                                             scans=scan_files or None)
            folder = save_capture(capture, out / capture.capture_id)
            for task, heat in heatmaps.items():
                write_heatmap(folder / f"gt_{task}.png", heat)
            folders.append(folder)
    return folders


# ---------------------------------------------------------------------------- preview


def draw_landmarks(image: np.ndarray, landmarks_px: np.ndarray, *, highlight: int | None = None
                   ) -> np.ndarray:
    """The image with the 21-point hand skeleton drawn on it."""
    out = image.copy()
    pts = np.round(np.asarray(landmarks_px)).astype(int)
    for a, b in HAND_CONNECTIONS:
        cv2.line(out, tuple(pts[a]), tuple(pts[b]), (255, 255, 255), 2, cv2.LINE_AA)
        cv2.line(out, tuple(pts[a]), tuple(pts[b]), (40, 40, 40), 1, cv2.LINE_AA)
    for i, p in enumerate(pts):
        colour = (255, 40, 40) if 1 <= i <= 4 else (40, 120, 255)
        cv2.circle(out, tuple(p), 3, colour, -1, cv2.LINE_AA)
    if highlight is not None:
        cv2.circle(out, tuple(pts[highlight]), 8, (0, 255, 0), 2, cv2.LINE_AA)
    return out


def preview_sheet(root: Path, *, tile: tuple[int, int] = (320, 240)) -> np.ndarray:
    """A contact sheet of a dataset: per pair, an exocentric image with its landmarks, an
    egocentric image, and a test image with its GT heatmap over it.
    """
    from gaafdex_core.hand.landmarks import FINGER_LANDMARKS

    root = Path(root)
    exo_root = root / EXO_DIR
    if not exo_root.is_dir():
        raise InputError(root, EXO_DIR, "an FAH-layout dataset folder",
                         "no such folder")
    rows = []
    w, h = tile
    for task_dir in sorted(p for p in exo_root.iterdir() if p.is_dir()):
        for tool_dir in sorted(p for p in task_dir.iterdir() if p.is_dir()):
            task, tool = task_dir.name, tool_dir.name
            tiles = []
            exo = sorted(tool_dir.glob("*.jpg"))
            if exo:
                img = read_color(exo[0])
                lm_path = exo[0].with_suffix(".landmarks.json")
                if lm_path.exists():
                    rec = json.loads(lm_path.read_text())
                    finger = rec.get("synthetic", {}).get("functional_finger")
                    hl = FINGER_LANDMARKS[finger][3] if finger in FINGER_LANDMARKS else None
                    img = draw_landmarks(img, rec["landmarks_px"], highlight=hl)
                tiles.append(img)
            ego = sorted((root / EGO_DIR / task / tool).glob("*.jpg"))
            tiles.append(read_color(ego[0]) if ego else np.zeros((h, w, 3), np.uint8))
            test = sorted((root / TEST_DIR / task / tool).glob("*.jpg"))
            if test:
                img = read_color(test[0])
                gt_path = root / GT_DIR / task / tool / f"{test[0].stem}.png"
                if gt_path.exists():
                    img = blend_heat(img, read_heatmap(gt_path), "heat_over_rgb", 0.6)
                tiles.append(img)
            else:
                tiles.append(np.zeros((h, w, 3), np.uint8))
            tiles = [cv2.resize(t, (w, h), interpolation=cv2.INTER_AREA) for t in tiles]
            row = np.concatenate(tiles, axis=1)
            cv2.rectangle(row, (0, 0), (190, 26), (255, 255, 255), -1)
            cv2.putText(row, f"{task} {tool}", (6, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                        (20, 20, 20), 1, cv2.LINE_AA)
            rows.append(row)
    if not rows:
        raise InputError(exo_root, None, "at least one task/tool folder", "none")
    # two rows of triples side by side, so the sheet stays readable
    if len(rows) % 2:
        rows.append(np.full_like(rows[0], 255))
    pairs = [np.concatenate([rows[i], np.full((h, 8, 3), 255, np.uint8), rows[i + 1]], axis=1)
             for i in range(0, len(rows), 2)]
    return np.concatenate(pairs, axis=0)
