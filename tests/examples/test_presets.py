from __future__ import annotations

from pathlib import Path

import pytest

hydra = pytest.importorskip("hydra")
from omegaconf import OmegaConf  # noqa: E402

from torchrl_r2.training.config import configs_from_dict  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[2] / "examples" / "configs"
PRESETS = sorted(p.stem for p in (CONFIGS / "preset").glob("*.yaml"))


def _compose(*overrides):
    with hydra.initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = hydra.compose(config_name="config", overrides=list(overrides))
    return configs_from_dict(OmegaConf.to_container(cfg, resolve=False), run_dir="/tmp/x")


class TestPresets:
    @pytest.mark.parametrize("preset", PRESETS)
    def test_every_preset_builds_valid_configs(self, preset):
        _compose(f"preset={preset}")

    def test_ablation_presets(self):
        assert {"no_decoder", "r2dreamer_da", "half_batch"} <= set(PRESETS)
        model, _ = _compose("preset=no_decoder")
        assert model.rep_loss == "none"
        model, train = _compose("preset=r2dreamer_da")
        assert (model.rep_loss, train.random_shift) == ("r2dreamer", 3)
        model, train = _compose("preset=half_batch")
        assert (train.batch_size, train.batch_length, train.train_ratio) == (8, 64, 512)
        _, default = _compose()
        assert (default.random_shift, default.batch_size) == (0, 16)

    def test_the_cpu_demo_ends_with_ten_episodes_and_the_random_baseline(self):
        model, train = _compose("preset=cpu_demo")
        assert (train.final_episodes, train.random_baseline) == (10, True)
        # Only the evaluation schedule changed for the final evaluation: the learner's settings stay.
        assert (train.eval_every, train.eval_episodes, train.video_every) == (5000, 1, 1)
        assert (train.frames, train.action_repeat, train.train_ratio, model.lr) == (10000, 4, 128, 3.0e-4)
        _, default = _compose()
        assert (default.final_episodes, default.random_baseline) == (10, False)

    @pytest.mark.parametrize("rep_loss", ["infonce", "dreamerpro"])
    def test_baselines_selectable(self, rep_loss):
        model, _ = _compose(f"model.rep_loss={rep_loss}")
        assert model.rep_loss == rep_loss

    def test_torchrl_maths_selectable(self):
        model, _ = _compose()
        assert (model.straight_through, model.kl_unimix, model.discount_first_step, model.optimizer) == (
            "gumbel", 0.0, True, "laprop"
        )
        model, _ = _compose(
            "model.straight_through=probs", "model.kl_unimix=0.01", "model.discount_first_step=false",
            "model.optimizer=torchrl",
        )
        assert (model.straight_through, model.kl_unimix, model.discount_first_step, model.optimizer) == (
            "probs", 0.01, False, "torchrl"
        )


def _leaves(tree: dict, prefix: str = "") -> set[str]:
    keys = set()
    for key, value in tree.items():
        if isinstance(value, dict):
            keys |= _leaves(value, f"{prefix}{key}.")
        else:
            keys.add(f"{prefix}{key}")
    return keys


def test_the_metaworld_config_has_every_field_of_the_dmc_config():
    import yaml

    configs = Path(__file__).resolve().parents[2] / "examples" / "configs"
    dmc = yaml.safe_load((configs / "config.yaml").read_text())
    metaworld = yaml.safe_load((configs / "metaworld.yaml").read_text())
    for tree in (dmc, metaworld):
        tree.pop("hydra")
    # Meta-World states its 500-frame episodes; DMC leaves time_limit to the task's suite.
    assert _leaves(metaworld) - {"env.time_limit"} == _leaves(dmc)
