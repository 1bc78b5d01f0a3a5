"""The default recipe's losses, pinned: every ``loss_*`` of two learner updates, for each method.

The fixture ``data/pinned_losses.json`` holds the exact float values (``float.hex``) of the
tiny model's first two updates on fixed ``make_sample`` batches, recorded with the CPU
capability it names. On that capability the values must match to the bit (``rtol=0,
atol=0``): a change to how the learner is assembled must not change what it computes. On
another one the float rounding differs (``benchmarks/RESULTS.md``, "Bitwise reproducibility
holds per CPU"), so the values are compared with a relative tolerance of ``1e-4`` there.

Regenerate (only for a change that means to alter the losses, and say so in the CHANGELOG)::

    PYTHONPATH=. python tests/test_pinned_losses.py
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest
import torch
from torchrl.data import OneHot

from torchrl_r2 import R2DreamerConfig, make_agent, make_sample

FIXTURE = Path(__file__).parent / "data" / "pinned_losses.json"
METHODS = ("r2dreamer", "dreamer", "infonce", "dreamerpro", "none")
#: Each method from pixels with continuous actions, and two more cases: the one-hot actor, and
#: vector observations (the MLP encoder and, for Dreamer, the MLP decoder).
CASES = {
    **{method: (method, "continuous", (3, 64, 64)) for method in METHODS},
    "r2dreamer_one_hot": ("r2dreamer", "one_hot", (3, 64, 64)),
    "dreamer_vector": ("dreamer", "continuous", (5,)),
}
ACTION_DIM = 2
UPDATES = 2
#: The ``loss_*`` entries that a case no longer returns, by design: the method "none" built a Barlow Twins
#: loss at weight 0, whose ``loss_model_barlow`` was a constant zero (it added nothing to the sum or the
#: gradient); it builds the shared terms alone now (``DecoderFreeWorldModelLoss``).
DROPPED: dict[str, set[str]] = {"none": {"loss_model_barlow"}}


def _config(method: str) -> R2DreamerConfig:
    return R2DreamerConfig(size="tiny", method=method, imagination_horizon=4, warmup_updates=0, lr=1e-3)


def losses_of(case: str) -> list[dict[str, str]]:
    """``float.hex`` of every ``loss_*`` entry of :data:`UPDATES` updates of the learner of ``case``."""
    method, actions, observation_shape = CASES[case]
    torch.manual_seed(0)
    config = _config(method)
    spaces = {"action_spec": OneHot(3)} if actions == "one_hot" else {"action_dim": ACTION_DIM}
    agent = make_agent(config, observation_shape=observation_shape, **spaces)
    generator = torch.Generator().manual_seed(1)
    updates = []
    for _ in range(UPDATES):
        batch = make_sample(
            config, **spaces, batch=3, length=6, observation_shape=observation_shape, generator=generator
        )
        metrics = agent.update(batch)
        updates.append({key: float(value).hex() for key, value in sorted(metrics.items()) if key.startswith("loss_")})
    return updates


def _capability() -> str:
    return torch.backends.cpu.get_cpu_capability()


@pytest.fixture(scope="module")
def pinned() -> dict:
    return json.loads(FIXTURE.read_text())


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_losses_are_the_pinned_ones(case, pinned):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        found = losses_of(case)
    finally:
        torch.set_num_threads(threads)
    expected = pinned["losses"][case]
    exact = pinned["cpu_capability"] == _capability()
    for step, (mine, theirs) in enumerate(zip(found, expected, strict=True)):
        theirs = {key: value for key, value in theirs.items() if key not in DROPPED.get(case, set())}
        assert sorted(mine) == sorted(theirs), f"{case}, update {step}: the loss entries differ"
        for key, value in theirs.items():
            got, want = float.fromhex(mine[key]), float.fromhex(value)
            if exact:
                assert got == want, f"{case}, update {step}, {key}: {got!r} != pinned {want!r}"
            else:
                assert math.isclose(got, want, rel_tol=1e-4, abs_tol=1e-6), (case, step, key, got, want)


if __name__ == "__main__":  # regenerate the fixture (see the module docstring)
    torch.set_num_threads(1)
    FIXTURE.write_text(
        json.dumps({"cpu_capability": _capability(), "losses": {case: losses_of(case) for case in CASES}}, indent=1)
        + "\n"
    )
    print(f"wrote {FIXTURE}", file=sys.stderr)
