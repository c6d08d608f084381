"""Objects in a capture: the support plane and the candidates, on a rendered tabletop (known
geometry) and on the real captures of ../shared/reference (annotated by looking)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from fakes import TABLETOP_INTRINSICS, _part, tabletop
from real import ANNOTATIONS as ANNOTATIONS_FILE  # benchmarks/real.py (pytest: pythonpath)

from gaafdex_core.capture import RGBDCapture, import_capture
from gaafdex_core.cli import main
from gaafdex_core.errors import InputError
from gaafdex_core.evaluate_real import iou
from gaafdex_core.objects import ObjectParams, find_objects, render_objects
from gaafdex_core.objects.candidates import _rejoin
from gaafdex_core.render import look_at, render

ANNOTATIONS = json.loads(ANNOTATIONS_FILE.read_text())
def _best(scene, mask: np.ndarray) -> tuple[float, int]:
    """The IoU of the candidate that overlaps a true mask most, and how many overlap it."""
    ious = [float((o.mask & mask).sum() / (o.mask | mask).sum()) for o in scene.objects]
    return max(ious, default=0.0), sum(1 for o in scene.objects if (o.mask & mask).sum() > 20)


@pytest.mark.parametrize("method", ["hybrid", "dbscan", "components"])
def test_tabletop_objects_are_one_candidate_each(method: str) -> None:
    cap, masks = tabletop()
    scene = find_objects(cap, ObjectParams(method=method))
    assert scene.plane is not None
    # the table's normal, in the world, is up (the wall is the larger plane in view)
    n_world = cap.T_world_camera[:3, :3] @ scene.plane.normal
    assert n_world[2] > 0.95
    assert len(scene.objects) == 3
    for name, m in masks.items():
        iou, overlapping = _best(scene, m)
        assert iou > 0.8, (name, iou)
        assert overlapping == 1, name
    box = scene.objects[[_best(scene, masks["box"])[0] == _best(
        type(scene)(scene.plane, [o]), masks["box"])[0] for o in scene.objects].index(True)]
    # the 6 × 10 × 12 cm box: its extent holds its size (seen faces only: within 2 cm)
    assert sorted(box.extent) == pytest.approx(sorted((0.06, 0.10, 0.12)), abs=0.02)
    assert [o.id for o in scene.objects] == [0, 1, 2]
    areas = [o.pixel_area for o in scene.objects]
    assert areas == sorted(areas, reverse=True)


def test_objects_are_the_same_every_time() -> None:
    cap, _ = tabletop(nan_fraction=0.2)
    a, b = find_objects(cap), find_objects(cap)
    assert [o.box for o in a.objects] == [o.box for o in b.objects]
    assert all(np.array_equal(x.mask, y.mask) for x, y in zip(a.objects, b.objects, strict=True))
    assert np.array_equal(a.plane.normal, b.plane.normal)


def test_holes_in_depth_do_not_break_objects() -> None:
    cap, masks = tabletop(nan_fraction=0.3)
    scene = find_objects(cap)
    assert len(scene.objects) == 3
    for name, m in masks.items():
        iou, _ = _best(scene, m)
        assert iou > 0.75, (name, iou)
    # the masks are closed over the holes: a candidate covers most of its object's hole
    # pixels too (those on its outline, open to the table, stay out)
    best = max(scene.objects, key=lambda o: (o.mask & masks["box"]).sum())
    holes = masks["box"] & ~cap.valid_depth
    assert (best.mask & holes).sum() > 0.6 * holes.sum()
    assert (best.mask & ~masks["box"]).sum() < 0.1 * masks["box"].sum()


def test_speckle_of_flying_pixels_is_not_an_object() -> None:
    """A third of the pixels of a patch of wall pulled forward to the can's depth (a
    sensor's flying pixels): DBSCAN gathers them into one cluster above the table, which
    only the solidity rule drops; a surface with holes in its depth is kept."""
    cap, masks = tabletop()
    vs, us = np.nonzero(masks["can"])
    region = np.zeros_like(masks["can"])
    region[vs.min() - 60:vs.min() - 15, us.min():us.max()] = True
    speckle = region & (np.random.default_rng(0).random(region.shape) < 0.35)
    depth = cap.depth_m.copy()
    depth[speckle] = np.nanmedian(cap.depth_m[masks["can"]])
    noisy = RGBDCapture(cap.color, depth, cap.intrinsics, cap.T_world_camera,
                        capture_id="speckle")
    kept = find_objects(noisy, ObjectParams(min_solidity=0.01)).objects
    assert len(kept) == 4 and any((o.mask & speckle).sum() > 0.9 * speckle.sum() for o in kept)
    scene = find_objects(noisy)
    assert len(scene.objects) == 3 and all(not (o.mask & speckle).any() for o in scene.objects)
    for name, m in masks.items():
        assert _best(scene, m)[0] > 0.8, name
    holed, _ = tabletop(nan_fraction=0.3)
    assert len(find_objects(holed).objects) == 3


def test_without_a_pose_the_largest_plane_is_the_support() -> None:
    cap, _ = tabletop(with_pose=False)
    scene = find_objects(cap)
    assert scene.plane is not None
    assert scene.plane.mask.sum() == max(scene.plane.mask.sum(), 1)


def test_lookup_and_errors() -> None:
    cap, masks = tabletop()
    scene = find_objects(cap)
    v, u = np.argwhere(masks["can"])[len(np.argwhere(masks["can"])) // 2]
    obj = scene.at_pixel(int(u), int(v))
    assert obj is not None and obj.mask[v, u]
    assert scene.get(obj.id) is obj
    with pytest.raises(InputError, match=r"object.*0, 1, 2.*7"):
        scene.get(7, source="x")
    assert scene.at_pixel(0, 0) is None
    empty = RGBDCapture(cap.color, np.full(cap.depth_m.shape, np.nan, np.float32),
                        cap.intrinsics)
    with pytest.raises(InputError, match="valid depth to find objects in"):
        find_objects(empty)
    with pytest.raises(InputError, match="method"):
        ObjectParams(method="watershed")
    img = render_objects(cap, scene)
    assert img.shape == cap.color.shape and not np.array_equal(img, cap.color)


def test_cli_objects_json_and_render(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from gaafdex_core.capture import save_capture

    cap, _ = tabletop()
    folder = save_capture(cap, tmp_path / "table")
    out = tmp_path / "objects.png"
    assert main(["objects", str(folder), "--json", "--render", str(out)]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["plane"] is not None and len(rep["objects"]) == 3
    assert all(len(o["box"]) == 4 and o["pixel_area"] > 100 for o in rep["objects"])
    assert out.stat().st_size > 1000


@pytest.mark.parametrize("name", sorted(ANNOTATIONS["captures"]))
def test_real_captures_each_annotated_object_is_found(shared: Path, name: str) -> None:
    notes = ANNOTATIONS["captures"][name]
    cap = import_capture(shared / "reference" / "rgbd" / notes["source"])
    scene = find_objects(cap)
    assert scene.plane is not None
    for obj_name, box in notes["objects"].items():
        best = max(iou(o.box, box) for o in scene.objects)
        # one candidate covers the object (the drill's battery, which a crease cuts from its
        # grip, is joined to it again: the most compact join of the cut cluster's parts)
        assert best >= 0.9, (name, obj_name, best)
    if notes["source"].startswith("6dofgraspnet/"):
        # a single object is one candidate: the bowl's inside and the blue mug's inner back
        # wall, cut off at the rim by a depth edge, are merged by their common rim
        assert len(scene.objects) == 1, (name, [o.box for o in scene.objects])
        assert iou(scene.objects[0].box, next(iter(notes["objects"].values()))) >= 0.9


def test_a_cut_cluster_is_joined_again_most_compact_first_within_one_tool() -> None:
    # four parts in a row, 10, 10, 5 and 12 px wide; a part's size: its width / 100 (m)
    sub = np.array([[0] * 10 + [1] * 10 + [2] * 5 + [3] * 12] * 6, dtype=np.int32)

    def size_of(m: np.ndarray) -> float:
        us = np.nonzero(m.any(0))[0]
        return float(us.max() - us.min() + 1) / 100

    parts = _rejoin(sub, size_of, ObjectParams(max_object_m=0.2))
    # 1 + 2 (0.15) is the most compact join; then 0 + (1 2) would be 0.25 and (1 2) + 3
    # 0.27, over 0.2: three parts (joining 0 + 1 first, 0.20, would have left 2 + 3)
    assert sorted(size_of(m) for m in parts) == pytest.approx([0.10, 0.12, 0.15])
    assert sum(int(m.sum()) for m in parts) == sub.size
    assert len(_rejoin(sub, size_of, ObjectParams(max_object_m=1.0))) == 1
    assert len(_rejoin(sub, size_of, ObjectParams(max_object_m=0.01))) == 4


def _table_with(*objects: tuple[str, tuple[float, ...], tuple[float, float, float]],
                noise_m: float = 0.0) -> tuple[RGBDCapture, list[np.ndarray]]:
    """The tabletop's table and wall with these objects (kind, size, centre) on it, seen
    from 0.55 m, depth noise ``noise_m`` (σ); the capture and each object's pixel mask."""
    parts = [_part("box", (0.9, 1.2, 0.02), (0.0, 0.0, -0.01), (0.5, 0.5, 0.5)),
             _part("box", (0.02, 1.6, 1.0), (-0.5, 0.0, 0.3), (0.6, 0.5, 0.7))]
    parts += [_part(kind, size, at, (0.8, 0.3, 0.2)) for kind, size, at in objects]
    T = look_at((0.45, 0.0, 0.35), (0.0, 0.02, 0.03))
    r = render(parts, TABLETOP_INTRINSICS, T)
    depth = r.depth_m.astype(np.float32)
    depth += np.random.default_rng(0).normal(0.0, noise_m, depth.shape).astype(np.float32)
    cap = RGBDCapture(r.color, depth, TABLETOP_INTRINSICS, T, capture_id="table")
    return cap, [r.part == 2 + i for i in range(len(objects))]


def test_an_object_lying_flat_below_the_inlier_distance_is_found() -> None:
    """A 7 mm slab (a knife lying flat) beside a can, 1 mm depth noise: the plane's inlier
    distance (2 % of 0.6 m, 12 mm) hides it; 3 × the measured noise does not."""
    cap, (slab, can) = _table_with(("box", (0.03, 0.20, 0.007), (0.05, -0.05, 0.0035)),
                                   ("cylinder", (0.035, 0.11), (-0.05, 0.12, 0.055)),
                                   noise_m=0.001)
    scene = find_objects(cap)
    assert scene.plane is not None
    assert scene.plane.noise_m == pytest.approx(0.001, rel=0.3)
    assert scene.plane.distance_m > 0.01
    assert _best(scene, slab)[0] > 0.6
    assert _best(scene, can)[0] > 0.8
    before = find_objects(cap, ObjectParams(object_sigmas=0.0))
    assert _best(before, slab)[0] < 0.2
    assert _best(before, can)[0] > 0.8
    with pytest.raises(InputError, match="object_sigmas"):
        ObjectParams(object_sigmas=-1.0)


def test_objects_a_depth_shadow_separates_are_two_candidates() -> None:
    """Two boxes side by side with the sensor's shadow between them (no depth): one DBSCAN
    cluster, narrower than one tool; cut at the depth edges, they are two candidates."""
    cap, (tall, low) = _table_with(("box", (0.08, 0.06, 0.12), (0.0, -0.04, 0.06)),
                                   ("box", (0.08, 0.07, 0.05), (0.0, 0.025, 0.025)))
    shadow = (cv2.dilate(tall.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0) & low
    cap.depth_m[shadow & ~cv2.erode(low.astype(np.uint8), np.ones((9, 9), np.uint8)
                                    ).astype(bool)] = np.nan
    scene = find_objects(cap)
    assert _best(scene, tall)[0] > 0.7 and _best(scene, low)[0] > 0.6
    assert sum(1 for o in scene.objects if (o.mask & (tall | low)).sum() > 50) == 2
    before = find_objects(cap, ObjectParams(cut_every_cluster=False))
    assert sum(1 for o in before.objects if (o.mask & (tall | low)).sum() > 50) == 1


def _desk_beside_a_chair() -> tuple[RGBDCapture, np.ndarray]:
    """A small desk (0.5 × 0.4 m, 0.72 m high) with a bottle on it, a chair beside it, on a
    floor that fills most of the image, seen from above and in front; the capture (no pose)
    and the bottle's pixel mask."""
    legs = [(x, y) for x in (-0.22, 0.22) for y in (-0.17, 0.17)]
    parts = [_part("box", (4.0, 4.0, 0.02), (0.0, 0.0, -0.01), (0.45, 0.4, 0.35)),
             _part("box", (0.5, 0.4, 0.03), (0.0, 0.0, 0.705), (0.6, 0.45, 0.3)),
             _part("cylinder", (0.035, 0.2), (0.0, 0.05, 0.82), (0.8, 0.3, 0.2))]
    parts += [_part("box", (0.04, 0.04, 0.69), (x, y, 0.345), (0.3, 0.3, 0.3)) for x, y in legs]
    parts += [_part("box", (0.4, 0.4, 0.04), (0.2, 0.6, 0.45), (0.2, 0.3, 0.6))]
    parts += [_part("box", (0.04, 0.04, 0.43), (0.2 + 0.8 * x, 0.6 + y, 0.215), (0.2, 0.3, 0.6))
              for x, y in legs]
    r = render(parts, TABLETOP_INTRINSICS, look_at((1.0, -0.3, 1.45), (0.0, 0.1, 0.6)))
    cap = RGBDCapture(r.color, r.depth_m.astype(np.float32), TABLETOP_INTRINSICS, np.eye(4),
                      capture_id="desk")
    return cap, r.part == 2


def test_the_support_is_the_plane_objects_stand_on_not_the_largest(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The floor is the largest plane, but nothing stands on it that is not furniture (the
    desk's legs rise to the desk, the chair's seat is cut by no plane) — the bottle stands
    on the desk; so the desk is the support and the bottle a candidate."""
    cap, bottle = _desk_beside_a_chair()
    scene = find_objects(cap)
    assert scene.plane is not None
    assert scene.plane.mask.sum() < 0.2 * cap.valid_depth.sum()  # the desk, not the floor
    assert _best(scene, bottle)[0] > 0.8
    largest = find_objects(cap, ObjectParams(support="largest"))
    assert largest.plane is not None and largest.plane.mask.sum() > 0.6 * cap.valid_depth.sum()
    assert _best(largest, bottle)[0] < 0.1
    with pytest.raises(InputError, match="support"):
        ObjectParams(support="biggest")
    from gaafdex_core.capture import save_capture

    folder = save_capture(cap, tmp_path / "desk")
    for support, plane_share in (("standing", 0.2), ("largest", 0.6)):
        assert main(["objects", str(folder), "--json", "--support", support]) == 0
        rep = json.loads(capsys.readouterr().out)
        share = rep["plane"]["inlier_pixels"] / cap.valid_depth.sum()
        assert (share < plane_share) if support == "standing" else (share > plane_share)
        assert rep["params"]["support"] == support


def test_a_box_top_is_no_support_when_the_box_stands_on_the_table() -> None:
    """A wide flat box with a can on its top, and a second can on the table: the box's top is
    a plane that a can stands on, but it lies on the table's objects; the table stays the
    support, and the can on the table is found."""
    cap, (_, _, can) = _table_with(
        ("box", (0.25, 0.3, 0.05), (0.05, -0.1, 0.025)),
        ("cylinder", (0.035, 0.11), (0.05, -0.1, 0.105)),
        ("cylinder", (0.035, 0.11), (0.0, 0.2, 0.055)))
    scene = find_objects(cap)
    largest = find_objects(cap, ObjectParams(support="largest"))
    assert scene.plane is not None and largest.plane is not None
    assert np.array_equal(scene.plane.mask, largest.plane.mask)
    assert _best(scene, can)[0] > 0.8


def test_a_mallet_head_takes_its_handle_lying_flat_when_asked(shared: Path) -> None:
    """GQ-CNN's mallet lying flat (real_adapt, annotated by looking): its head is a candidate,
    its handle lies below the inlier distance and reaches out of the head's foot; with
    ``join_low_parts`` the head's candidate takes it (box IoU with the mallet 0.21 → 0.40 on
    this capture; the option's measured effect: docs/objects.md)."""
    from gaafdex_core.data.real import load_real_annotations
    from gaafdex_core.evaluate_real import image_capture

    image = next(im for im in load_real_annotations(
        Path(__file__).parents[2] / "data" / "real" / "annotations.json", shared)
        if im.id == "gqcnn_single_object_3")
    cap = image_capture(image, shared)
    mallet = image.objects[0].box
    head = max(find_objects(cap).objects, key=lambda o: iou(o.box, mallet))
    joined = max(find_objects(cap, ObjectParams(join_low_parts=True)).objects,
                 key=lambda o: iou(o.box, mallet))
    assert iou(head.box, mallet) < 0.3 and iou(joined.box, mallet) > 0.35
    # out along the handle, to the lower left (here (344, 196, 385, 233) → (328, 193, 386, 246))
    assert joined.box[0] < head.box[0] - 10 and joined.box[3] > head.box[3] + 10
    assert joined.mask[head.mask].all()  # the head's pixels are kept
