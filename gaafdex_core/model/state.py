"""Tensors loaded into a module, checked first: each expected one present, of its shape and
finite, and no unknown ones — every failure names the file and the tensor."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import torch
from torch import nn

from gaafdex_core.errors import InputError


def load_state_checked(module: nn.Module, state: Mapping[str, torch.Tensor | None],
                       source: str | Path, *, allow_extra: bool = False) -> None:
    """Load ``state`` into ``module`` (as float32) after checking every tensor against the
    module's own; ``allow_extra``: tensors the module has no use for are ignored."""
    expected = module.state_dict()
    for key, want in expected.items():
        got = state.get(key)
        if got is None:
            raise InputError(source, key, f"a tensor of shape {tuple(want.shape)}",
                             "it is missing")
        if tuple(got.shape) != tuple(want.shape):
            raise InputError(source, key, f"shape {tuple(want.shape)}", tuple(got.shape))
        if got.is_floating_point() and not torch.isfinite(got).all():
            bad = int((~torch.isfinite(got)).sum())
            raise InputError(source, key, "finite weights",
                             f"{bad} of {got.numel()} values NaN or infinite")
    extra = sorted(set(state) - set(expected))
    if extra and not allow_extra:
        raise InputError(source, extra[0], "only the tensors of the model", "an unknown tensor")
    module.load_state_dict({k: state[k].float() for k in expected})  # type: ignore[union-attr]
