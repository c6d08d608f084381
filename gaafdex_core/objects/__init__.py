"""Objects in a capture: the support surface found in the depth, the object candidates on it,
and the square crops around them that the model sees.

1. The capture's valid depth is back-projected; RANSAC finds up to ``max_planes`` planes in
   a voxel-downsampled copy of the cloud, the largest first (our own, seeded: Open3D's
   ``segment_plane`` runs in parallel and is not repeatable; inlier distance
   ``plane_distance_rel`` × the median depth, at least ``plane_distance_min_m``: a RealSense
   D435's depth noise grows with depth). The largest must hold ``min_plane_fraction`` of the
   points, a later one ``min_support_fraction``. The support is the plane that objects stand
   on (``support="standing"``, :func:`~gaafdex_core.objects.plane.standing_pixels`: a small
   desk, not the floor around it); when nothing stands on any, or with
   ``support="largest"``, the one whose normal is nearest to up when the capture's pose
   tells up (a table, not the wall behind it), else the largest.
2. Object points are those above the plane by more than the inlier distance and at most
   ``max_height_m``, whose foot on the plane falls inside the plane's own footprint (the
   convex hull of its inliers, on a grid in the plane: a tabletop's objects stand on it;
   walls and people behind the table's edge do not). With no support plane, every point is
   a candidate point. Points above ``object_sigmas`` × the plane's measured noise (its
   inliers' robust spread, at least ``plane_distance_min_m``) but within the inlier
   distance are *low*: step 3 finds the objects lying flat among them.
3. Candidates, by ``method``: ``dbscan`` (Open3D's DBSCAN on the object points
   voxel-downsampled at ``voxel_m``, ``eps_m`` apart, every pixel then taking its voxel's
   label); ``components`` (connected components of the object pixels in the image, cut where
   neighbouring depths jump by more than ``edge_rel`` × depth or the surface folds inwards
   by more than ``crease_deg``, a concave crease where one object meets another);
   ``hybrid`` (the default): DBSCAN, and every cluster (``cut_every_cluster``; else only
   one wider than ``max_object_m``, more than one hand-held tool) cut into components and
   neighbouring parts joined again, the most compact join first, while the join fits
   ``max_object_m`` (:func:`_rejoin`: a cut through one object is undone; parts the sensor's
   shadow separates stay apart). With ``object_sigmas``, the low points and the candidates
   cut into components, and each piece that holds no candidate is one more (a knife lying
   flat, :func:`_flat_objects`; with ``join_low_parts``, ours and off by default, a candidate
   also takes the low part of its piece that reaches out of its foot, a mallet's handle).
   Parts under ``min_pixels`` are noise, and so are parts whose pixels are mostly isolated
   (under ``min_solidity`` of them with at least 5 of their 8 neighbours in the part or
   without depth, :func:`solidity`: a wall at the table's back edge has its feet on the footprint's
   border, and its depth noise scatters a random part of its pixels onto the table, which
   DBSCAN can gather into one cluster); a part lying mostly (``contained_fraction``)
   inside a larger one's box is merged into it, and so are two parts whose tops are one
   circle at one height (an open container's wall and its inside, :func:`_merge_rims`);
   candidates wider than ``max_candidate_m`` (a wall, a shelf) are dropped.
   Each candidate's mask is closed over the depth holes inside it (a sensor's holes on
   shiny or dark surfaces).

Failure modes (docs/objects.md): objects that touch, in 3-D, closer than ``eps_m`` become one
candidate (a mug against a bottle); objects lying flat lower than 3 × the depth noise (a
blade, a cable) are not found; an object larger than the table's visible part is cut at the
footprint.

The jobs, one module each: :mod:`~gaafdex_core.objects.scene` (the values: parameters, the
plane, candidates, a drawing), :mod:`~gaafdex_core.objects.plane` (step 1),
:mod:`~gaafdex_core.objects.candidates` (steps 2–3), :mod:`~gaafdex_core.objects.target`
(what a prediction runs on), :mod:`~gaafdex_core.objects.crops` (the model's crops and the
paste-back).
"""

from gaafdex_core.objects.candidates import find_objects, objects_or_none, solidity
from gaafdex_core.objects.crops import (
    CROP_ASPECT,
    CROP_MARGIN,
    crop_box,
    crop_image,
    crop_map,
    masked_heat,
    paste_map,
)
from gaafdex_core.objects.plane import find_support_plane
from gaafdex_core.objects.scene import (
    METHODS,
    ObjectCandidate,
    ObjectParams,
    SceneObjects,
    SupportPlane,
    render_objects,
)
from gaafdex_core.objects.target import Target

__all__ = ["CROP_ASPECT", "CROP_MARGIN", "METHODS", "ObjectCandidate", "ObjectParams",
           "SceneObjects", "SupportPlane", "Target", "crop_box", "crop_image", "crop_map",
           "find_objects", "find_support_plane", "masked_heat", "objects_or_none", "paste_map",
           "render_objects", "solidity"]
