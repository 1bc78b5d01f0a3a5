"""Smoke test of an installed torchrl-r2 (a wheel in a fresh environment, no extras).

Run from outside the checkout by ``scripts/check_package.sh``. It checks that the package imports
from the environment and not from a source tree, that a decoder-free world-model loss runs on a
TensorDict batch as a TorchRL user calls it, and that one learner update of ``make_agent`` gives
finite losses. Exits non-zero on the first failure.
"""

from __future__ import annotations

import importlib.metadata
import math
import sys
from pathlib import Path

import torch

import torchrl_r2
from torchrl_r2 import R2DreamerConfig, make_agent, make_sample
from torchrl_r2.objectives import BarlowTwinsWorldModelLoss, barlow_twins_loss

installed_at = Path(torchrl_r2.__file__).resolve()
if "site-packages" not in installed_at.parts:
    sys.exit(f"smoke: torchrl_r2 was imported from {installed_at}, not from an installed package")
distribution = importlib.metadata.version("torchrl-r2")
if distribution != torchrl_r2.__version__:
    sys.exit(f"smoke: the installed distribution is {distribution}, torchrl_r2.__version__ {torchrl_r2.__version__}")
print(f"smoke: torchrl_r2 {torchrl_r2.__version__} from {installed_at.parent}")

# The Barlow Twins term on its own: a view against itself has a unit correlation diagonal, so
# without the redundancy term the loss is (1 - (N - 1) / N)^2 per feature, almost nothing.
torch.manual_seed(0)
views = torch.randn(256, 8)
invariance = float(barlow_twins_loss(views, views, redundancy_weight=0.0))
if not 0.0 <= invariance < 1e-3:
    sys.exit(f"smoke: barlow_twins_loss of a view against itself is {invariance}, expected about 0")
print(f"smoke: barlow_twins_loss of a view against itself {invariance:.2e}")

# One learner update, as the README shows it.
config = R2DreamerConfig(size="tiny")
agent = make_agent(config, action_dim=6)
if not isinstance(agent.loss_module.model_loss, BarlowTwinsWorldModelLoss):
    sys.exit(f"smoke: make_agent's world-model loss is {type(agent.loss_module.model_loss).__name__}")
batch = make_sample(config, 6, batch=4, length=8)
# The world-model loss alone, TensorDict in and loss_* out, as in a TorchRL pipeline.
model_losses, _ = agent.loss_module.model_loss(batch.clone())
print(
    "smoke: BarlowTwinsWorldModelLoss writes",
    ", ".join(sorted(k for k in model_losses.keys() if k.startswith("loss_"))),
)
metrics = agent.update(batch)
losses = {name: float(value) for name, value in metrics.items() if name.startswith("loss_")}
if not losses or not all(math.isfinite(value) for value in losses.values()):
    sys.exit(f"smoke: the update's losses are missing or not finite: {losses}")
print("smoke: one make_agent update:", ", ".join(f"{name} {value:.3f}" for name, value in sorted(losses.items())))
