"""The model's proposals for the review app: what it needs of a model, and a bounded cache of
proposals per capture × task, shared by every tab, that waits for a model still loading."""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Protocol

import numpy as np

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.errors import InputError
from gaafdex_core.grasp import GraspProposal
from gaafdex_core.hand import InspireHand

DEFAULT_CACHED_PROPOSALS = 64


class ProposalModel(Protocol):
    """What the session needs of a model (:class:`gaafdex_core.predict.Predictor` is one)."""

    @property
    def name(self) -> str: ...

    @property
    def version(self) -> str | None: ...

    def predict(self, capture: RGBDCapture, task: str, *, hand: InspireHand | None = None
                ) -> tuple[GraspProposal, dict[str, np.ndarray]]: ...


class PredictionCache:
    """Model proposals per (capture id, task), the ``capacity`` most recently used, shared by
    every session of a server. ``model`` is None when there is none (``unavailable`` says
    why)."""

    def __init__(self, model: ProposalModel | None, *, hand: InspireHand | None = None,
                 unavailable: str | None = None,
                 capacity: int = DEFAULT_CACHED_PROPOSALS, loaded: bool = True) -> None:
        self.model = model
        self.hand = hand
        self.unavailable = unavailable
        self.capacity = capacity
        self._loaded = threading.Event()
        if loaded:
            self._loaded.set()
        self._cache: OrderedDict[tuple[str, str], tuple[GraspProposal, np.ndarray]] = \
            OrderedDict()
        self._cache_lock = threading.Lock()
        self._inference_lock = threading.Lock()

    def set_model(self, model: ProposalModel | None, *, unavailable: str | None = None
                  ) -> None:
        """The model, once loaded (``loaded=False`` at construction: loading elsewhere), or
        None with the reason; whoever waits for it goes on."""
        self.model, self.unavailable = model, unavailable
        self._loaded.set()

    def wait_loaded(self, timeout: float | None = None) -> bool:
        """Wait until the model is loaded, or known to be unavailable."""
        return self._loaded.wait(timeout)

    @property
    def model_name(self) -> str:
        """The model's name for people."""
        return self.model.name if self.model is not None else "no model"

    @property
    def checkpoint_version(self) -> str | None:
        """The checkpoint's name and weights hash (None without a model)."""
        return self.model.version if self.model is not None else None

    def cached(self, capture_id: str, task: str) -> bool:
        """Whether the proposal is in the cache."""
        return (capture_id, task) in self._cache

    def __len__(self) -> int:
        return len(self._cache)

    def _lookup(self, key: tuple[str, str]) -> tuple[GraspProposal, np.ndarray] | None:
        with self._cache_lock:
            hit = self._cache.get(key)
            if hit is not None:
                self._cache.move_to_end(key)
            return hit

    def get(self, capture: RGBDCapture, task: str) -> tuple[GraspProposal, np.ndarray]:
        """The proposal and its fine heatmap (computed once while cached)."""
        key = (capture.capture_id, task)
        hit = self._lookup(key)  # a cached answer never waits for a running inference
        if hit is not None:
            return hit
        self.wait_loaded()
        with self._inference_lock:  # one inference at a time (the prefetch, other tabs)
            hit = self._lookup(key)
            if hit is not None:
                return hit
            if self.model is None:
                raise InputError(None, "--checkpoint", "a model checkpoint",
                                 self.unavailable or "none loaded")
            proposal, maps = self.model.predict(capture, task, hand=self.hand)
            with self._cache_lock:
                self._cache[key] = (proposal, maps["fine"])
                while len(self._cache) > self.capacity:
                    self._cache.popitem(last=False)
            return proposal, maps["fine"]
