"""A method from outside the package is one module of its own, named in ``model.method_modules``.

``tests/simclr_method.py`` is that module: its settings, its network, its loss and its registry
entry, registered when it is imported. Named in the config, it trains through ``make_agent`` and
through the Hydra recipe (``model.method_modules=[simclr_method] model/method=simclr
model.method.temperature=...``) with no file of the package touched.
"""

from __future__ import annotations

import doctest
import importlib
import sys
from pathlib import Path

import pytest
import torch

from torchrl_r2 import R2DreamerConfig, make_agent, make_sample, method_names
from torchrl_r2.methods import METHODS

CONFIGS = Path(__file__).resolve().parents[1] / "examples" / "configs"
A = 2
MODULE = "simclr_method"


@pytest.fixture
def forget_simclr():
    """Each test imports the module afresh (and so registers the method), and leaves the registry as it was."""
    sys.modules.pop(MODULE, None)
    yield
    sys.modules.pop(MODULE, None)
    if "simclr" in method_names():
        METHODS.unregister("simclr")


def _updated(config: R2DreamerConfig) -> tuple[dict, torch.nn.Module]:
    torch.manual_seed(0)
    agent = make_agent(config, A)
    before = agent.nets.projector.linear.weight.detach().clone()
    metrics = agent.update(make_sample(config, A, batch=2, length=4))
    assert not torch.equal(agent.nets.projector.linear.weight, before)  # the network is trained
    return metrics, agent.loss_module.model_loss


def test_trains_through_make_agent(forget_simclr):
    assert "simclr" not in method_names()
    config = R2DreamerConfig(
        size="tiny", method_modules=(MODULE,), method={"name": "simclr", "temperature": 0.5}, imagination_horizon=2
    )
    assert type(config.method).__name__ == "SimCLRSettings" and config.method.temperature == 0.5
    metrics, loss = _updated(config)
    assert torch.isfinite(metrics["loss_model_simclr"]) and metrics["loss_model_simclr"] > 0
    assert float(loss.temperature) == 0.5 and config.loss_weight_table()["loss_model_simclr"] == 1.0
    with pytest.raises(ValueError, match="SimCLRSettings.temperature must be > 0, got 0.0"):
        config.replace(method={"name": "simclr", "temperature": 0.0})


def test_trains_through_the_hydra_recipe(forget_simclr):
    hydra = pytest.importorskip("hydra")
    from omegaconf import OmegaConf

    from torchrl_r2.training.recipe import method_modules_in, register_recipe
    from torchrl_r2.training.run_config import configs_from_dict

    overrides = [
        f"model.method_modules=[{MODULE}]",
        "model/method=simclr",
        "model.method.temperature=0.25",
        "model.size=tiny",
        "model.imagination_horizon=2",
    ]
    register_recipe(method_modules=method_modules_in(overrides))  # as examples/r2dreamer_dmc.py does
    with hydra.initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        composed = hydra.compose(config_name="config", overrides=overrides)
    tree = OmegaConf.to_container(composed, resolve=True)
    model, _ = configs_from_dict(tree, run_dir="unused")
    assert (model.method.name, model.method.temperature, model.method_modules) == ("simclr", 0.25, (MODULE,))
    metrics, loss = _updated(model)
    assert torch.isfinite(metrics["loss_model_simclr"]) and float(loss.temperature) == 0.25
    # A saved config.json names the module: it loads in a process that never imported it.
    sys.modules.pop(MODULE)
    METHODS.unregister("simclr")
    assert R2DreamerConfig(**tree["model"]).method.temperature == 0.25


@pytest.mark.parametrize("module", ["torchrl_r2.methods", "torchrl_r2.methods.registry", "torchrl_r2.config"])
def test_a_registered_method_leaves_the_doctests_true(forget_simclr, module):
    # The examples that show the registry name the built-in methods without listing all of them,
    # so a method registered later (or a new built-in one) changes none of them.
    importlib.import_module(MODULE)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)  # pytest's doctest_optionflags default
    tests = doctest.DocTestFinder().find(importlib.import_module(module), module)
    for test in tests:
        runner.run(test)
    assert tests and runner.failures == 0
