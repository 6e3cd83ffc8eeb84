"""Exponential moving average of a model's weights (Polyak averaging), for validation and the saved checkpoint.

The averaged copy changes slowly where the trained weights swing from step to step, so a mask metric measured on it
says more about the epoch than about its last few batches. Updates follow the optimiser steps:
``avg ← d·avg + (1 − d)·w`` with ``d = min(decay, (1 + n) / (10 + n))`` after the ``n``-th update, so the random
initial weights are forgotten within the first steps. Floating-point parameters and buffers (BatchNorm's running
statistics) are averaged; integer buffers (BatchNorm's batch counter) are copied.
"""

from __future__ import annotations

import torch


class WeightAverage:
    """The running average of ``model``'s state (a detached copy on the model's device)."""

    def __init__(self, model: torch.nn.Module, decay: float, updates: int = 0,
                 state: dict[str, torch.Tensor] | None = None):
        if not 0.0 < decay < 1.0:
            raise ValueError(f"weight-average decay must be in (0, 1), got {decay}")
        self.decay = decay
        self.updates = updates
        src = state if state is not None else model.state_dict()
        ref = model.state_dict()
        self.state = {k: src[k].detach().clone().to(ref[k].device) for k in ref}

    def rate(self) -> float:
        """The decay the next update uses."""
        return min(self.decay, (1.0 + self.updates) / (10.0 + self.updates))

    @torch.no_grad()
    def update(self, model: torch.nn.Module) -> None:
        d = self.rate()
        for k, v in model.state_dict().items():
            a = self.state[k]
            if a.is_floating_point():
                a.mul_(d).add_(v.detach(), alpha=1.0 - d)
            else:
                a.copy_(v)
        self.updates += 1

    def copy_to(self, model: torch.nn.Module) -> torch.nn.Module:
        """Load the averaged weights into ``model`` (another instance of the same network); returns it."""
        model.load_state_dict(self.state)
        return model
