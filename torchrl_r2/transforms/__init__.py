"""TensorDict transforms (image augmentation)."""

from __future__ import annotations

from torchrl_r2.transforms.random_shift import RandomShift

__all__ = ["RandomShift"]
