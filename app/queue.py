"""The review queue of a session: every scene × task to review, their saved statuses, the
progress, and the next one without a final record."""

from __future__ import annotations

from typing import TYPE_CHECKING

from gaafdex_app.scenes import CaptureCache, SceneEntry, review_pairs
from gaafdex_core.errors import InputError
from gaafdex_core.records import FINAL_STATUSES, ReviewStore, record_id


class ReviewQueue:
    """What :class:`~gaafdex_app.session.ReviewSession` knows of the whole folder."""

    scenes: list[SceneEntry]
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

    def next_unreviewed(self) -> tuple[int, str] | None:
        """Open the next scene × task without a final record, after the current one (scenes
        whose images cannot be read are passed over)."""
        pairs = self.pairs()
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

