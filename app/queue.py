"""The review queue of a session: every scene × task to review, their saved statuses, the
progress, and the next one without a final record — in folder order, or by the proposals'
confidence (:mod:`gaafdex_core.confidence`: most doubtful first, or least), optionally only
those below a confidence.

A pair's confidence is known once its proposal has been made or read (the proposals the app
made, and with ``--proposals DIR`` every batch proposal before the model runs); in a
confidence order the pairs not yet scored come after the scored ones, in folder order."""

from __future__ import annotations

from typing import TYPE_CHECKING

from gaafdex_app.predictions import PredictionCache
from gaafdex_app.scenes import CaptureCache, SceneEntry, review_pairs
from gaafdex_core.errors import InputError
from gaafdex_core.records import FINAL_STATUSES, ReviewStore, record_id

#: the queue orders: folder order, most doubtful first, least doubtful first (quick accepts)
QUEUE_ORDERS = ("folder", "doubtful", "sure")


class ReviewQueue:
    """What :class:`~gaafdex_app.session.ReviewSession` knows of the whole folder."""

    scenes: list[SceneEntry]
    predictions: PredictionCache
    #: one of :data:`QUEUE_ORDERS`
    order: str = "folder"
    #: Next unreviewed visits only pairs whose confidence is below this (1: every pair;
    #: below 1, the pairs not yet scored are passed over)
    below: float = 1.0
    store: ReviewStore
    captures: CaptureCache
    scene_index: int
    task: str | None
    _pairs: list[tuple[int, str]] | None

    if TYPE_CHECKING:  # the session's own
        def open_scene(self, index: int, task: str | None = None) -> None: ...

    def pairs(self) -> list[tuple[int, str]]:
        """Every (scene index, task) to review (:func:`~gaafdex_app.scenes.review_pairs`;
        the scene list is fixed, so they are listed once)."""
        if self._pairs is None:
            self._pairs = review_pairs(self.scenes)
        return self._pairs

    def status_of(self, index: int, task: str, statuses: dict[str, str] | None = None
                  ) -> str:
        """The saved status of a scene × task ('unreviewed' when there is no record);
        ``statuses`` is :meth:`ReviewStore.statuses`, when the caller asks for many."""
        rid = record_id(self.scenes[index].capture_id, task)
        status = statuses.get(rid) if statuses is not None else self.store.status(rid)
        return status or "unreviewed"

    def progress(self, statuses: dict[str, str] | None = None) -> tuple[int, int]:
        """(reviewed, total) over :meth:`pairs`."""
        statuses = self.store.statuses() if statuses is None else statuses
        pairs = self.pairs()
        return (sum(self.status_of(i, t, statuses) in FINAL_STATUSES for i, t in pairs),
                len(pairs))

    def set_order(self, order: str, below: float = 1.0) -> None:
        """The queue's order (:data:`QUEUE_ORDERS`) and its filter."""
        if order not in QUEUE_ORDERS:
            raise InputError(None, "queue order", " or ".join(QUEUE_ORDERS), order)
        if not 0.0 <= below <= 1.0:
            raise InputError(None, "below", "a confidence in [0, 1]", below)
        self.order, self.below = order, float(below)

    def confidence_of(self, index: int, task: str) -> float | None:
        """The confidence of a pair's proposal (None: not scored yet)."""
        return self.predictions.confidence(self.scenes[index].capture_id, task)

    def ordered_pairs(self) -> list[tuple[int, str]]:
        """:meth:`pairs` in the queue's order, filtered by :attr:`below`."""
        pairs = self.pairs()
        if self.order == "folder" and self.below >= 1.0:
            return pairs
        scored = [(p, self.confidence_of(*p)) for p in pairs]
        known = [(p, c) for p, c in scored if c is not None and (self.below >= 1.0
                                                                 or c < self.below)]
        unknown = [p for p, c in scored if c is None] if self.below >= 1.0 else []
        if self.order == "folder":
            return [p for p, _ in known]
        sign = 1.0 if self.order == "doubtful" else -1.0
        return [p for p, _ in sorted(known, key=lambda pc: sign * pc[1])] + unknown  # stable

    def scored(self) -> int:
        """How many pairs have a confidence."""
        return sum(self.confidence_of(*p) is not None for p in self.pairs())

    def next_unreviewed(self) -> tuple[int, str] | None:
        """Open the next scene × task without a final record, after the current one, in the
        queue's order (scenes whose images cannot be read are passed over)."""
        pairs = self.ordered_pairs()
        statuses = self.store.statuses()
        here = (self.scene_index, self.task)
        start = pairs.index(here) + 1 if here in pairs else 0
        for i, t in pairs[start:] + pairs[:start]:
            if (self.status_of(i, t, statuses) in FINAL_STATUSES
                    or self.captures.error(self.scenes[i])):
                continue
            try:
                self.open_scene(i, t)
            except InputError:
                if self.captures.error(self.scenes[i]):  # its images are broken: go on
                    continue
                raise
            return i, t
        return None

