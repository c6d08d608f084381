"""How sure a proposal is (issue 35): its parts, from what the pipeline already computed, and
one calibrated probability that an operator accepts it without correction.

The parts (each in [0, 1], higher = surer; None where it does not apply):

- ``object_margin``: the object choice, best vs second candidate, relative to the best
  (None: one candidate, or the object was given);
- ``task_probability``: the heads' task score on what the model saw;
- ``heat_concentration``: 1 − the fine map's entropy over the pixels it may cover (the
  object's, or the image's), normalised by their log-count;
- ``heat_peak_share``: the map's mass within a tenth of the object's (image's) diagonal of
  its peak;
- ``heat_on_object``: the share of the map (before it was cut to the object) on the object;
- ``gesture_probability`` / ``gesture_margin``: the model's probability of the gesture used,
  and its top-1 − top-2 margin (1 when the named tool fixed the gesture);
- ``depth_at_contact``: the share of valid depth (on the object) in a window at the contact
  (None: the capture has no depth);
- ``normal_agreement``: |cos| between the surface normals fitted in a small and a large
  window at the contact;
- ``hand_clearance``: the share of the posed hand's surface points not hidden more than
  2 cm behind the surface the camera sees;
- ``registration_fitness``: a registered known tool's fitness (None: none registered);
- ``maps_agree``: whether a second opinion puts the part where the map does — 1 − the
  distance between the peaks of the heads' map and the part memory's (the checkpoint's own
  ``<stem>.parts.safetensors``, or ``--part-memory``), over the object's diagonal (None: no
  memory of the tool and task, or the map is a registration's).

:class:`Calibration` combines them: the probability that the contact is on the functional
part (a logistic regression on the standardised contact parts, a missing part counting as
the average one) times the probability that the gesture is right (one on the gesture parts),
fitted on review outcomes (:func:`fit_calibration`), written beside the checkpoint as
``<stem>.confidence.json``. The *weakest* part is the one
that lowers the probability most against an average proposal; :data:`PART_WORDS` says it in
a few words for the operator.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gaafdex_core.errors import InputError
from gaafdex_core.io import beside_checkpoint, read_json, write_json
from gaafdex_core.proposal import CONFIDENCE_PARTS as PARTS

#: what the operator reads when a part is the weakest
PART_WORDS = {
    "object_margin": "two objects close",
    "task_probability": "task unlikely here",
    "heat_concentration": "heat spread out",
    "heat_peak_share": "heat spread out",
    "heat_on_object": "heat off the object",
    "gesture_probability": "gesture unsure",
    "gesture_margin": "gesture unsure",
    "depth_at_contact": "no depth at contact",
    "normal_agreement": "surface uneven at contact",
    "hand_clearance": "hand inside the scene",
    "registration_fitness": "fit loose",
    "maps_agree": "memory disagrees",
}

FORMAT = "gaafdex-confidence"
VERSION = 3
#: the versions read: version 2's files lack ``maps_agree`` (weight 0 for it)
READ_VERSIONS = (2, 3)
DEPTH_WINDOW_PX = 7


# ---------------------------------------------------------------------------- the parts


def choice_margin(scores: Sequence[float], chosen: int) -> float | None:
    """(chosen − best other) / chosen, clipped to [0, 1]; None with fewer than two."""
    if len(scores) < 2:
        return None
    s = np.asarray(scores, dtype=np.float64)
    other = float(np.max(np.delete(s, chosen)))
    top = float(s[chosen])
    return float(np.clip((top - other) / top, 0.0, 1.0)) if top > 0 else 0.0


def map_parts(fine: np.ndarray, mask: np.ndarray | None = None,
              box: Sequence[int] | None = None) -> dict[str, float]:
    """``heat_concentration`` and ``heat_peak_share`` of a fine map (H×W, ≥ 0); ``mask``:
    the pixels it may cover (the object's), ``box`` the object's [u0, v0, u1, v1] (its
    diagonal sets the peak's radius; the image's without)."""
    heat = np.clip(np.nan_to_num(np.asarray(fine, dtype=np.float64)), 0.0, None)
    total = heat.sum()
    if total <= 0:
        return {"heat_concentration": 0.0, "heat_peak_share": 0.0}
    p = heat / total
    support = int(mask.sum()) if mask is not None and mask.any() else heat.size
    nz = p[p > 0]
    entropy = float(-(nz * np.log(nz)).sum())
    concentration = 1.0 - entropy / np.log(max(support, 2))
    h, w = heat.shape
    u0, v0, u1, v1 = box if box is not None else (0, 0, w, h)
    radius = 0.1 * float(np.hypot(u1 - u0, v1 - v0))
    pv, pu = np.unravel_index(int(np.argmax(heat)), heat.shape)
    r = int(np.ceil(radius))
    ys, xs = np.mgrid[max(0, pv - r):min(h, pv + r + 1), max(0, pu - r):min(w, pu + r + 1)]
    near = (ys - pv) ** 2 + (xs - pu) ** 2 <= radius ** 2
    share = float(p[ys[near], xs[near]].sum())
    return {"heat_concentration": float(np.clip(concentration, 0.0, 1.0)),
            "heat_peak_share": float(np.clip(share, 0.0, 1.0))}


def maps_agree(fine: np.ndarray, other: np.ndarray | None,
               box: Sequence[int] | None = None) -> float | None:
    """1 − the distance between two maps' peaks over the object's (``box``; else the image's)
    diagonal, clipped to [0, 1]; None without a second map (or with an empty one)."""
    if other is None:
        return None
    a = np.nan_to_num(np.asarray(fine, dtype=np.float64))
    b = np.nan_to_num(np.asarray(other, dtype=np.float64))
    if a.shape != b.shape:
        raise ValueError(f"maps of {a.shape} and {b.shape}")
    if not (b > 0).any() or not (a > 0).any():
        return None
    h, w = a.shape
    u0, v0, u1, v1 = box if box is not None else (0, 0, w, h)
    diag = max(float(np.hypot(u1 - u0, v1 - v0)), 1.0)
    av, au = np.unravel_index(int(np.argmax(a)), a.shape)
    bv, bu = np.unravel_index(int(np.argmax(b)), b.shape)
    return float(np.clip(1.0 - np.hypot(int(au) - int(bu), int(av) - int(bv)) / diag, 0.0, 1.0))


def gesture_parts(gesture_scores: Sequence[float] | None, gesture_id: int, *,
                  given: bool) -> dict[str, float | None]:
    """``gesture_probability`` and ``gesture_margin`` (1, 1 when the tool fixed the
    gesture; None, None without scores)."""
    if given:
        return {"gesture_probability": 1.0, "gesture_margin": 1.0}
    if gesture_scores is None:
        return {"gesture_probability": None, "gesture_margin": None}
    p = np.sort(np.asarray(gesture_scores, dtype=np.float64))[::-1]
    return {"gesture_probability": float(gesture_scores[gesture_id]),
            "gesture_margin": float(p[0] - p[1])}


def depth_parts(capture: Any, pixel: tuple[int, int], mask: np.ndarray | None, *,
                joints: Mapping[str, float] | None = None,
                T_camera_hand: np.ndarray | None = None, hand: Any = None
                ) -> dict[str, float | None]:
    """``depth_at_contact``, ``normal_agreement`` and ``hand_clearance`` at a contact pixel
    of an :class:`~gaafdex_core.capture.RGBDCapture` (all None when it has no depth)."""
    from gaafdex_core.grasp import (
        HAND_SAMPLES,
        HIDDEN_MARGIN_M,
        ContactParams,
        hidden_depth,
        surface_normal,
    )
    from gaafdex_core.hand.surface import hand_surface_points

    none: dict[str, float | None] = {"depth_at_contact": None, "normal_agreement": None,
                                     "hand_clearance": None}
    valid = capture.valid_depth
    if not valid.any():
        return none
    u, v = int(pixel[0]), int(pixel[1])
    r = DEPTH_WINDOW_PX
    win = (slice(max(0, v - r), v + r + 1), slice(max(0, u - r), u + r + 1))
    ok = valid[win] if mask is None else (valid & mask)[win]
    out = dict(none, depth_at_contact=float(ok.mean()))
    z = capture.depth_m[v, u]
    if np.isfinite(z) and z > 0:
        from gaafdex_core.geometry import backproject_pixels

        point = backproject_pixels(capture.depth_m, np.array([u]), np.array([v]),
                                   capture.intrinsics)[0]
        small = surface_normal(capture, (u, v), point, ContactParams(normal_window_px=3))
        large = surface_normal(capture, (u, v), point, ContactParams(normal_window_px=11))
        out["normal_agreement"] = float(abs(np.dot(small, large)))
    if joints is not None and T_camera_hand is not None and hand is not None:
        pts = hand_surface_points(hand, joints, HAND_SAMPLES)
        T = np.asarray(T_camera_hand, dtype=np.float64)
        cam = pts @ T[:3, :3].T + T[:3, 3]
        hidden = hidden_depth(capture, cam, HIDDEN_MARGIN_M)
        out["hand_clearance"] = float((hidden <= 0).mean())
    return out


def proposal_parts(capture: Any, proposal: Any, fine: np.ndarray, *, task_score: float,
                   mask: np.ndarray | None = None, box: Sequence[int] | None = None,
                   on_object: float | None = None, choice: Sequence[float] = (),
                   chosen: int = 0, gesture_given: bool = False, hand: Any = None,
                   fitness: float | None = None, other: np.ndarray | None = None
                   ) -> dict[str, float | None]:
    """Every part of a :class:`~gaafdex_core.proposal.GraspProposal` made on a capture from
    ``fine`` (the map it used): the object (``mask``, ``box``; ``choice`` the scores that
    chose it, ``chosen`` its index), the task score, whether the tool fixed the gesture,
    a registration's ``fitness``, a second opinion's map (``other``)."""
    from gaafdex_core.hand.model import load_hand

    g = proposal.grasp
    return {"object_margin": choice_margin(choice, chosen), "task_probability": task_score,
            **map_parts(fine, mask, box), "heat_on_object": on_object,
            **gesture_parts(proposal.gesture_scores, g.gesture_id, given=gesture_given),
            **depth_parts(capture, g.contact_pixel, mask, joints=g.joints,
                          T_camera_hand=np.asarray(proposal.T_camera_hand),
                          hand=hand or load_hand()),
            "registration_fitness": fitness, "maps_agree": maps_agree(fine, other, box)}


# ---------------------------------------------------------------------------- calibration


#: the parts that bear on the gesture; every other part bears on the contact (the object, the
#: map, the depth, the hand, a registration)
GESTURE_PARTS = ("gesture_probability", "gesture_margin")
CONTACT_PARTS = tuple(k for k in PARTS if k not in GESTURE_PARTS)


@dataclass(frozen=True)
class Logistic:
    """A logistic regression on the standardised parts (a missing part: the average one)."""

    mean: np.ndarray
    scale: np.ndarray
    weights: np.ndarray
    bias: float

    def contributions(self, parts: Mapping[str, float | None]) -> np.ndarray:
        """Each part's term of the logit, against an average proposal."""
        x = np.array([np.nan if parts.get(k) is None else float(parts[k])  # type: ignore[arg-type]
                      for k in PARTS])
        z = (x - self.mean) / self.scale
        return np.where(np.isfinite(z), z, 0.0) * self.weights

    def probability(self, parts: Mapping[str, float | None]) -> float:
        """The modelled probability."""
        logit = float(self.contributions(parts).sum() + self.bias)
        return float(1.0 / (1.0 + np.exp(-np.clip(logit, -30.0, 30.0))))

    def to_json(self) -> dict[str, Any]:
        """Its fields as lists and a number."""
        return {"mean": self.mean.tolist(), "scale": self.scale.tolist(),
                "weights": self.weights.tolist(), "bias": self.bias}


@dataclass(frozen=True)
class Calibration:
    """P(accepted without correction) = P(the contact is on the functional part) × P(the
    gesture is right): one :class:`Logistic` on :data:`CONTACT_PARTS`, one on
    :data:`GESTURE_PARTS` (what decides each is apart, so the contact's probability alone
    ranks the contact misses)."""

    contact: Logistic
    gesture: Logistic
    fitted_on: str = ""
    source: str | None = None

    def probability(self, parts: Mapping[str, float | None]) -> float:
        """P(accepted without correction)."""
        return self.contact.probability(parts) * self.gesture.probability(parts)

    def weakest(self, parts: Mapping[str, float | None]) -> str | None:
        """The part that lowers the probability most against an average proposal (None
        when none lowers it)."""
        contrib = self.contact.contributions(parts) + self.gesture.contributions(parts)
        present = [i for i, k in enumerate(PARTS) if parts.get(k) is not None]
        if not present:
            return None
        i = min(present, key=lambda j: contrib[j])
        return PARTS[i] if contrib[i] < 0 else None

    def assess(self, parts: Mapping[str, float | None]) -> dict[str, Any]:
        """The proposal's ``confidence``: probability (and its contact and gesture factors),
        parts, weakest part and its words."""
        weakest = self.weakest(parts)
        return {"probability": round(self.probability(parts), 4),
                "contact_probability": round(self.contact.probability(parts), 4),
                "gesture_probability": round(self.gesture.probability(parts), 4),
                "parts": rounded_parts(parts), "weakest": weakest,
                "why": PART_WORDS[weakest] if weakest else None, "calibration": self.source}

    def to_json(self) -> dict[str, Any]:
        """The ``<stem>.confidence.json`` form."""
        return {"format": FORMAT, "version": VERSION, "parts": list(PARTS),
                "contact": self.contact.to_json(), "gesture": self.gesture.to_json(),
                "fitted_on": self.fitted_on}

    def save(self, path: str | Path) -> None:
        """Write it as JSON (atomically)."""
        write_json(Path(path), self.to_json())


def _logistic(obj: Any, path: str | Path, name: str, parts: Sequence[str]) -> Logistic:
    """One logistic of a file whose arrays follow ``parts``; a part of :data:`PARTS` the file
    does not list (it was written before the part existed) gets weight 0."""
    if not isinstance(obj, dict):
        raise InputError(path, name, "an object of mean, scale, weights and bias", obj)
    arrays = []
    for key in ("mean", "scale", "weights"):
        raw = obj.get(key)
        arr = np.asarray(raw) if isinstance(raw, list) else np.zeros(0)
        if (arr.shape != (len(parts),) or arr.dtype.kind not in "iuf"
                or not np.all(np.isfinite(arr))):
            raise InputError(path, f"{name}.{key}", f"{len(parts)} finite numbers", raw)
        arrays.append(arr.astype(np.float64))
    if not np.all(arrays[1] > 0):
        raise InputError(path, f"{name}.scale", "positive numbers", obj["scale"])
    bias = obj.get("bias")
    if isinstance(bias, bool) or not isinstance(bias, int | float) or not np.isfinite(bias):
        raise InputError(path, f"{name}.bias", "a finite number", bias)
    full = [np.zeros(len(PARTS)), np.ones(len(PARTS)), np.zeros(len(PARTS))]
    at = [PARTS.index(k) for k in parts]
    for whole, arr in zip(full, arrays, strict=True):
        whole[at] = arr
    mean, scale, weights = full
    return Logistic(mean, scale, weights, float(bias))


def load_calibration(path: str | Path) -> Calibration:
    """Read a ``<stem>.confidence.json``, every field checked (an :class:`InputError`
    naming it)."""
    obj = read_json(Path(path))
    if not isinstance(obj, dict):
        raise InputError(path, None, "a JSON object", type(obj).__name__)
    if obj.get("format") != FORMAT or obj.get("version") not in READ_VERSIONS:
        raise InputError(path, "format", f"{FORMAT} version "
                         + " or ".join(map(str, READ_VERSIONS)),
                         f"{obj.get('format')} {obj.get('version')}")
    parts = obj.get("parts")
    if (not isinstance(parts, list) or not parts
            or not all(isinstance(k, str) and k in PARTS for k in parts)
            or len(set(parts)) != len(parts)):
        raise InputError(path, "parts", f"distinct parts among {', '.join(PARTS)}", parts)
    return Calibration(_logistic(obj.get("contact"), path, "contact", parts),
                       _logistic(obj.get("gesture"), path, "gesture", parts),
                       str(obj.get("fitted_on", "")), str(path))


def calibration_path(checkpoint: str | Path) -> Path:
    """``<stem>.confidence.json`` beside a checkpoint's ``<stem>.json``."""
    return beside_checkpoint(checkpoint, ".confidence.json")


def find_calibration(checkpoint: str | Path | None) -> Calibration | None:
    """A checkpoint's calibration (:func:`calibration_path`), else the demo checkpoint's,
    else None."""
    from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT

    for ck in (checkpoint, DEMO_CHECKPOINT):
        if ck is not None and calibration_path(ck).is_file():
            return load_calibration(calibration_path(ck))
    return None


def assess(parts: Mapping[str, float | None], calibration: Calibration | None
           ) -> dict[str, Any]:
    """A proposal's ``confidence``: with a calibration, :meth:`Calibration.assess`; without,
    the parts alone (probability None)."""
    if calibration is not None:
        return calibration.assess(parts)
    return {"probability": None, "parts": rounded_parts(parts),
            "weakest": None, "why": None, "calibration": None}


def rounded_parts(parts: Mapping[str, float | None]) -> dict[str, float | None]:
    """Every part, rounded to 4 places for the JSON (None where it is missing)."""
    return {k: None if (v := parts.get(k)) is None else round(float(v), 4) for k in PARTS}


def fit_logistic(rows: Sequence[Mapping[str, float | None]], outcome: Sequence[bool], *,
                 parts: Sequence[str] = PARTS, l2: float = 1.0) -> Logistic:
    """Logistic regression of ``outcome`` on the rows' ``parts`` (Newton's method, an L2
    penalty of ``l2`` on the weights; the other parts, and a part missing from every row,
    get weight 0)."""
    y = np.asarray(outcome, dtype=np.float64)
    if len(rows) != len(y) or len(y) < 2 or y.min() == y.max():
        raise InputError(None, "outcomes", "outcomes of both kinds, one per row",
                         f"{len(rows)} rows, {int(y.sum())} of {len(y)} true")
    x = np.array([[np.nan if r.get(k) is None or k not in parts else float(r[k])  # type: ignore[arg-type]
                   for k in PARTS] for r in rows])
    mean = np.array([np.nanmean(c) if np.isfinite(c).any() else 0.0 for c in x.T])
    scale = np.array([np.nanstd(c) if np.isfinite(c).sum() > 1 else 1.0 for c in x.T])
    scale = np.where(scale > 1e-6, scale, 1.0)
    z = np.where(np.isfinite(x), (x - mean) / scale, 0.0)
    design = np.hstack([z, np.ones((len(z), 1))])
    beta = np.zeros(design.shape[1])
    penalty = np.full(design.shape[1], l2)
    penalty[-1] = 0.0
    for _ in range(100):
        p = 1.0 / (1.0 + np.exp(-np.clip(design @ beta, -30, 30)))
        grad = design.T @ (p - y) + penalty * beta
        hess = (design * (p * (1 - p))[:, None]).T @ design + np.diag(penalty + 1e-9)
        step = np.linalg.solve(hess, grad)
        beta -= step
        if np.abs(step).max() < 1e-8:
            break
    return Logistic(mean, scale, beta[:-1], float(beta[-1]))


def fit_calibration(rows: Sequence[Mapping[str, float | None]], contact_ok: Sequence[bool],
                    gesture_ok: Sequence[bool], *, l2: float = 1.0, fitted_on: str = "",
                    without: Sequence[str] = ()) -> Calibration:
    """The :class:`Calibration` of review outcomes: whether each row's contact was on the
    part, whether its gesture was right (the parts ``without`` left out: weight 0)."""
    contact = tuple(k for k in CONTACT_PARTS if k not in without)
    return Calibration(fit_logistic(rows, contact_ok, parts=contact, l2=l2),
                       fit_logistic(rows, gesture_ok, parts=GESTURE_PARTS, l2=l2), fitted_on)


# ---------------------------------------------------------------------------- measures


def expected_calibration_error(prob: Sequence[float], outcome: Sequence[bool], bins: int = 10
                               ) -> tuple[float, list[dict[str, float]]]:
    """ECE over ``bins`` equal-width bins, and the reliability diagram's rows (per bin: its
    range, count, mean probability, observed rate)."""
    p, y = np.asarray(prob, np.float64), np.asarray(outcome, np.float64)
    edges = np.linspace(0.0, 1.0, bins + 1)
    idx = np.clip(np.digitize(p, edges[1:-1]), 0, bins - 1)
    ece, table = 0.0, []
    for b in range(bins):
        sel = idx == b
        if not sel.any():
            continue
        ece += sel.mean() * abs(p[sel].mean() - y[sel].mean())
        table.append({"lo": float(edges[b]), "hi": float(edges[b + 1]), "n": int(sel.sum()),
                      "mean_probability": float(p[sel].mean()),
                      "observed": float(y[sel].mean())})
    return float(ece), table


def auroc(score: Sequence[float], positive: Sequence[bool]) -> float | None:
    """The area under the ROC curve of ``score`` for ``positive`` (ties counted half;
    None without both kinds)."""
    s, y = np.asarray(score, np.float64), np.asarray(positive, bool)
    pos, neg = s[y], s[~y]
    if not len(pos) or not len(neg):
        return None
    greater = (pos[:, None] > neg[None, :]).sum() + 0.5 * (pos[:, None] == neg[None, :]).sum()
    return float(greater / (len(pos) * len(neg)))
