from __future__ import annotations

import json
from pathlib import Path

import pytest

hydra = pytest.importorskip("hydra")
from omegaconf import OmegaConf  # noqa: E402

from torchrl_r2 import get_method  # noqa: E402
from torchrl_r2.training.recipe import register_recipe  # noqa: E402
from torchrl_r2.training.run_config import configs_from_dict  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[2] / "examples" / "configs"
PRESETS = sorted(p.stem for p in (CONFIGS / "preset").glob("*.yaml"))


#: Each CPU preset's composed config where it differs from the default composition, as a8fcae8 composed
#: them (before the presets shared ``cpu_base`` / ``cpu_pixels``): dotted path -> value. Changed since, on
#: purpose: cpu_demo and cpu_learning_check take ``env.shadow_size: 512``, ``train.collection: async`` and
#: ``train.weight_sync_every: 4`` (issue 21, the main job within 15 minutes on AVX2); cpu_demo trains
#: 30k frames with evaluations every 10k (issue 30: 933 updates left one seed in four near random).
PINNED = json.loads((Path(__file__).parent / "data" / "cpu_presets_composed.json").read_text())


def _tree(*overrides) -> dict:
    register_recipe()
    with hydra.initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = hydra.compose(config_name="config", overrides=list(overrides))
    return OmegaConf.to_container(cfg, resolve=False)


def _compose(*overrides):
    return configs_from_dict(_tree(*overrides), run_dir="/tmp/x")


def _get(config, path: str):
    for part in path.split("."):
        config = getattr(config, part)
    return config


def _differences(tree: dict, default: dict, prefix: str = "") -> dict:
    found = {}
    for key in sorted(set(tree) | set(default)):
        mine, theirs = tree.get(key, "<missing>"), default.get(key, "<missing>")
        if isinstance(mine, dict) and isinstance(theirs, dict):
            found.update(_differences(mine, theirs, f"{prefix}{key}."))
        elif mine != theirs:
            found[f"{prefix}{key}"] = mine
    return found


@pytest.mark.parametrize("preset", sorted(PINNED))
def test_a_cpu_preset_composes_as_it_did_before_the_shared_base(preset):
    tree, default = _tree(f"preset={preset}"), _tree()
    for composed in (tree, default):
        composed.pop("hydra", None)
    assert _differences(tree, default) == PINNED[preset]


def test_the_cpu_presets_share_one_base():
    for preset in PINNED:
        text = (CONFIGS / "preset" / f"{preset}.yaml").read_text()
        assert "  - cpu_pixels" in text or "  - cpu_base" in text, preset
        assert "warmup_updates" not in text and "threads" not in text, preset


class TestPresets:
    @pytest.mark.parametrize("preset", PRESETS)
    def test_every_preset_builds_valid_configs(self, preset):
        _compose(f"preset={preset}")

    def test_ablation_presets(self):
        assert {"no_decoder", "r2dreamer_da", "half_batch"} <= set(PRESETS)
        model, _ = _compose("preset=no_decoder")
        assert model.method.name == "none"
        model, train = _compose("preset=r2dreamer_da")
        assert (model.method.name, train.train.random_shift) == ("r2dreamer", 3)
        model, train = _compose("preset=half_batch")
        assert (train.train.batch_size, train.train.batch_length, train.train.train_ratio) == (8, 64, 512)
        _, default = _compose()
        assert (default.train.random_shift, default.train.batch_size) == (0, 16)

    def test_the_cpu_demo_ends_with_ten_episodes_and_the_random_baseline(self):
        model, train = _compose("preset=cpu_demo")
        assert (train.eval.final_episodes, train.eval.random_baseline) == (10, True)
        # Only the evaluation schedule changed for the final evaluation: the learner's settings stay.
        assert (train.eval.every, train.eval.episodes, train.eval.video_every) == (10000, 1, 1)
        assert (train.train.steps, train.env.action_repeat, train.train.train_ratio, model.lr) == (30000, 4, 64, 3.0e-4)
        assert train.eval.random_episodes == 100
        assert (model.cnn_kernel, train.train.batch_size, train.train.batch_length) == (3, 16, 16)
        assert (train.train.compile, train.train.mixed_precision) == ("regional", "auto")

    def test_the_learning_check_follows_the_demo_for_longer(self):
        demo_model, demo = _compose("preset=cpu_demo")
        model, train = _compose("preset=cpu_learning_check")
        assert model == demo_model
        same = (
            "env.task",
            "env.action_repeat",
            "train.batch_size",
            "train.batch_length",
            "train.train_ratio",
            "train.compile",
            "train.mixed_precision",
        )
        assert {k: _get(train, k) for k in same} == {k: _get(demo, k) for k in same}
        assert (train.train.steps, train.eval.final_episodes, train.eval.random_baseline) == (60000, 10, True)
        _, default = _compose()
        assert (default.eval.final_episodes, default.eval.random_baseline) == (10, False)

    @pytest.mark.parametrize("method", ["infonce", "dreamerpro"])
    def test_baselines_selectable(self, method):
        model, _ = _compose(f"model/method={method}")
        assert model.method == get_method(method).settings()

    def test_torchrl_maths_selectable(self):
        model, _ = _compose()
        assert (model.straight_through, model.kl_unimix, model.discount_first_step, model.optimizer) == (
            "gumbel",
            0.0,
            True,
            "laprop",
        )
        model, _ = _compose(
            "model.straight_through=probs",
            "model.kl_unimix=0.01",
            "model.discount_first_step=false",
            "model.optimizer=torchrl",
        )
        assert (model.straight_through, model.kl_unimix, model.discount_first_step, model.optimizer) == (
            "probs",
            0.01,
            False,
            "torchrl",
        )


class TestSuites:
    def test_dmc_is_the_default_suite(self):
        _, train = _compose()
        assert (train.env.task, train.env.time_limit) == ("walker_walk", 1000)

    def test_metaworld_group(self):
        # Meta-World's own 500-frame episodes come from the suite, not from the YAML.
        _, train = _compose("env=metaworld")
        assert (train.env.task, train.env.time_limit, train.env.action_repeat, train.env.num_envs) == (
            "assembly-v3",
            500,
            2,
            16,
        )
        _, train = _compose("env=metaworld", "env.task=door-open-v3", "env.time_limit=60")
        assert (train.env.task, train.env.time_limit) == ("door-open-v3", 60)

    def test_the_metaworld_preset_selects_the_suite(self):
        _, train = _compose("preset=metaworld_cpu_demo")
        assert (train.env.task, train.env.time_limit, train.train.steps, train.eval.final_episodes) == (
            "reach-v3",
            500,
            5000,
            2,
        )

    def test_crafter_group_has_the_authors_settings(self):
        # Action repeat 1 and 1000-frame episodes come from the suite, not from the YAML.
        model, train = _compose("env=crafter")
        assert (train.env.task, train.env.time_limit, train.env.action_repeat, train.env.num_envs) == (
            "crafter_reward",
            1000,
            1,
            1,
        )
        assert (train.train.steps, train.train.train_ratio, train.eval.episodes, model.size) == (
            1_010_000,
            512,
            10,
            "200M",
        )
        _, train = _compose("env=crafter", "env.task=crafter_noreward")
        assert train.env.task == "crafter_noreward"

    def test_the_crafter_presets_select_the_suite(self):
        model, train = _compose("preset=crafter")
        assert (train.env.task, train.device, model.size) == ("crafter_reward", "cuda", "200M")
        model, train = _compose("preset=crafter_cpu_demo")
        assert (train.env.task, train.env.time_limit, train.env.num_envs, train.train.steps) == (
            "crafter_reward",
            1000,
            1,
            2000,
        )
        assert (model.size, model.encoder, train.train.train_ratio, train.eval.final_episodes) == (
            "tiny",
            "torchrl",
            32,
            10,
        )
        assert train.eval.random_baseline

    def test_atari100k_group_has_the_authors_settings(self):
        model, train = _compose("env=atari100k")
        assert (train.env.task, train.env.time_limit, train.env.action_repeat, train.env.num_envs) == (
            "atari_pong",
            108_000,
            4,
            1,
        )
        assert (train.train.steps, train.train.train_ratio, model.size) == (410_000, 128, "200M")
        assert (train.eval.episodes, train.eval.final_episodes) == (100, 100)
        _, train = _compose("preset=atari100k", "env.task=atari_ms_pacman")
        assert (train.env.task, train.device, train.train.steps) == ("atari_ms_pacman", "cuda", 410_000)

    def test_the_atari_cpu_demo_selects_the_suite(self):
        model, train = _compose("preset=atari100k_cpu_demo")
        assert (train.env.task, train.env.time_limit, train.env.action_repeat, train.env.num_envs) == (
            "atari_breakout",
            4000,
            4,
            1,
        )
        assert (model.size, model.encoder, train.train.steps, train.train.train_ratio) == (
            "tiny",
            "torchrl",
            10_000,
            64,
        )
        assert (train.eval.final_episodes, train.eval.random_baseline) == (10, True)

    def test_memorymaze_group(self):
        # One Memory Maze step per agent step and 2000-step episodes come from the suite; the budget is
        # the authors' 1.001e8 frames counted as their trainer does, 2 per step.
        model, train = _compose("env=memorymaze")
        assert (train.env.task, train.env.time_limit, train.env.action_repeat, train.env.num_envs) == (
            "memory_maze_9x9",
            2000,
            1,
            1,
        )
        assert (train.train.steps, train.train.train_ratio, model.size) == (50_050_000, 512, "12M")
        assert (train.eval.every, train.logger.log_every) == (5000, 2500)
        _, train = _compose("env=memorymaze", "env.task=memory_maze_15x15")
        assert (train.env.task, train.env.time_limit) == ("memory_maze_15x15", 2000)

    def test_the_memorymaze_presets_select_the_suite(self):
        _, paper = _compose("preset=memorymaze")
        assert (paper.env.task, paper.train.steps, paper.device) == ("memory_maze_9x9", 50_050_000, "cuda")
        model, train = _compose("preset=memorymaze_cpu_demo")
        assert (train.env.task, train.env.time_limit, train.env.action_repeat, train.train.steps) == (
            "memory_maze_9x9",
            250,
            1,
            2000,
        )
        assert (model.size, model.encoder, train.train.train_ratio, train.env.num_envs) == ("tiny", "torchrl", 32, 1)
