"""The Hydra recipe has one source: the dataclasses. Every field is reachable and no YAML restates a default."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import pytest

hydra = pytest.importorskip("hydra")
import yaml  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from torchrl_r2 import R2DreamerConfig, get_method  # noqa: E402
from torchrl_r2.training import RunConfig  # noqa: E402
from torchrl_r2.training.recipe import register_recipe  # noqa: E402
from torchrl_r2.training.run_config import GROUPS, configs_from_dict, recipe_defaults  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "examples" / "configs"
# The recipe's own YAMLs; those under hydra/ configure Hydra itself (its launchers), not the recipe.
YAMLS = sorted(p for p in CONFIGS.rglob("*.yaml") if "hydra" not in p.relative_to(CONFIGS).parts)


def _composed(*overrides: str) -> dict:
    register_recipe()
    with hydra.initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        return OmegaConf.to_container(hydra.compose(config_name="config", overrides=list(overrides)))


def _leaves(tree: dict, prefix: str = "") -> dict:
    leaves = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            leaves.update(_leaves(value, f"{prefix}{key}."))
        else:
            leaves[f"{prefix}{key}"] = value
    return leaves


def _override(key: str, value) -> str:
    """``key=value`` in Hydra's override grammar."""
    if isinstance(value, bool) or value is None:
        return f"{key}={str(value).lower() if value is not None else 'null'}"
    if isinstance(value, list):
        return f"{key}=[{','.join(map(str, value))}]"
    return f"{key}={value}"


def _model_fields(config_class=R2DreamerConfig, prefix: str = "model.") -> dict:
    """Dotted recipe name -> field for every field of R2DreamerConfig, settings nested (the default method's)."""
    found = {}
    for item in dataclasses.fields(config_class):
        value = getattr(config_class(), item.name)
        if dataclasses.is_dataclass(value):
            found.update(_model_fields(type(value), f"{prefix}{item.name}."))
        else:
            found[f"{prefix}{item.name}"] = item.name
    return found


def _attribute(model: R2DreamerConfig, train: RunConfig, key: str):
    if key.startswith("model."):
        value = model
        for part in key.split(".")[1:]:
            value = getattr(value, part)
        return value
    value = train  # a run setting: its recipe path is its path in RunConfig
    for part in key.split("."):
        value = getattr(value, part)
    return value


def _run_paths() -> set[str]:
    """Every setting of RunConfig by its path: ``env.task``, ..., ``seed``."""
    paths = {f"{group}.{item.name}" for group, cls in GROUPS.items() for item in dataclasses.fields(cls)}
    return paths | {item.name for item in dataclasses.fields(RunConfig) if item.name not in GROUPS}


class TestEveryFieldIsReachable:
    def test_the_composed_recipe_has_every_field_once(self):
        leaves = set(_leaves(_composed()))
        assert leaves == set(_model_fields()) | _run_paths()

    def test_the_default_recipe_is_the_dataclass_defaults(self):
        model, train = configs_from_dict(_composed(), run_dir="/tmp/run")
        assert model == R2DreamerConfig()
        assert train == RunConfig(run_dir="/tmp/run")

    def test_every_field_can_be_set_from_the_command_line(self):
        # One changed, valid value per field; strings from their allowed values.
        strings = {
            "model.size": "tiny",
            "model.encoder": "torchrl",
            "model.straight_through": "probs",
            "model.optimizer": "torchrl",
            "env.task": "cheetah_run",
            "train.slices": "episode",
            "train.episode_starts": "torchrl",
            "logger.backend": "none",
            "env.backend": "parallel",
            "train.collection": "async",
            "train.compile": "regional",
            "train.replay_device": "cpu:0",  # cuda would clash with the flipped train.replay_memmap
            "logger.wandb_mode": "online",
            "run_dir": "/tmp/elsewhere",
            "resume": "/tmp/no_run",
            "device": "cuda",
        }
        special = {
            "env.time_limit": 500,
            "env.action_repeat": 4,
            "model.cnn_mults": [3, 4],
            "train.mixed_precision": True,
            "env.shadow_size": 512,
            "model.method_modules": ["json"],
        }

        def changed(key, value):
            if key in strings or key in special:
                return {**strings, **special}[key]
            if isinstance(value, bool):
                return not value
            if isinstance(value, int):
                return value + 1
            return value / 2 if value else 0.5

        defaults = _leaves(_composed())
        defaults.pop("model.method.name")  # the group's choice names the method (test_every_method_field...)
        values = {key: changed(key, value) for key, value in defaults.items()}
        assert set(values) - set(strings) - set(special) == {
            key for key, value in defaults.items() if not isinstance(value, (str, list)) and value is not None
        }
        # Vectors take no random shift: env.from_pixels changes in a second composition.
        for keys in (set(values) - {"env.from_pixels"}, {"env.from_pixels"}):
            model, train = configs_from_dict(_composed(*(_override(key, values[key]) for key in sorted(keys))))
            wrong = {
                key: (_attribute(model, train, key), values[key])
                for key in keys
                if _attribute(model, train, key)
                != (tuple(values[key]) if isinstance(values[key], list) else values[key])
            }
            assert not wrong

    @pytest.mark.parametrize("method", ["r2dreamer", "dreamer", "infonce", "dreamerpro", "none"])
    def test_every_method_field_can_be_set_from_the_command_line(self, method):
        settings = get_method(method).settings()
        overrides = [f"model/method={method}"]
        expected = {}
        for item in dataclasses.fields(settings):
            value = getattr(settings, item.name)
            if item.name != "name":
                expected[item.name] = value + 1 if isinstance(value, int) else value / 2
                overrides.append(f"model.method.{item.name}={expected[item.name]}")
        model, _ = configs_from_dict(_composed(*overrides), run_dir="/tmp/run")
        assert model.method == dataclasses.replace(settings, **expected)

    def test_a_field_of_another_method_is_refused(self):
        with pytest.raises(hydra.errors.ConfigCompositionException, match="model.method.lambda_barlow"):
            _composed("model/method=dreamer", "model.method.lambda_barlow=0.1")

    @pytest.mark.parametrize(
        ("override", "field", "value"),
        [
            ("env.task=reacher_easy", "env.task", "reacher_easy"),
            ("model/method=infonce", "model.method.name", "infonce"),
            ("train.steps=2000", "train.steps", 2000),
            ("eval.every=500", "eval.every", 500),
            ("logger.backend=tensorboard", "logger.backend", "tensorboard"),
            ("checkpoint.every=700", "checkpoint.every", 700),
            ("checkpoint.keep=3", "checkpoint.keep", 3),
            ("device=cuda", "device", "cuda"),
            ("seed=4", "seed", 4),
            ("model.method.lambda_barlow=0.1", "model.method.lambda_barlow", 0.1),
            ("model.loss_weights.loss_model_representation=0.2", "model.loss_weights.loss_model_representation", 0.2),
            ("model.kl_unimix=0.01", "model.kl_unimix", 0.01),
        ],
    )
    def test_the_readme_overrides(self, override, field, value):
        model, train = configs_from_dict(_composed(override), run_dir="/tmp/run")
        assert _attribute(model, train, field) == value

    def test_resume_continues_in_the_run_directory(self, tmp_path):
        _, train = configs_from_dict(_composed(f"resume={tmp_path}"), run_dir="/tmp/hydra_output")
        assert (train.resume, train.run_dir) == (str(tmp_path), str(tmp_path))

    def test_an_unknown_name_is_refused(self):
        with pytest.raises(hydra.errors.ConfigCompositionException, match="model.lambda_barlow"):
            _composed("model.lambda_barlow=0.1")  # now model.method.lambda_barlow
        with pytest.raises(hydra.errors.ConfigCompositionException, match="eval.often"):
            _composed("eval.often=3")


@pytest.mark.parametrize("path", YAMLS, ids=[str(p.relative_to(CONFIGS)) for p in YAMLS])
def test_no_yaml_restates_a_default(path):
    text = path.read_text()
    tree = yaml.safe_load(text) or {}
    tree.pop("defaults", None)
    tree.pop("hydra", None)
    group = path.parent.name if path.parent != CONFIGS else None
    if group and not text.startswith("# @package _global_"):
        tree = {group: tree}
    defaults = _leaves(recipe_defaults())
    # A preset that overrides the env group composes over that group's values (env=atari100k's 100
    # final episodes): setting one back to the recipe's default is then no restatement.
    for entry in yaml.safe_load(text).get("defaults", []) if group == "preset" else []:
        if isinstance(entry, dict) and "override /env" in entry:
            env_tree = yaml.safe_load((CONFIGS / "env" / f"{entry['override /env']}.yaml").read_text())
            env_tree.pop("hydra", None)
            defaults.update(_leaves(env_tree))
    for key, value in _leaves(tree).items():
        assert key in defaults, f"{path.name} sets {key}, which is not a setting of the recipe"
        assert value != defaults[key], f"{path.name} restates the default {key}={value!r}"


def test_the_entry_point_composes_the_demo():
    # The README's main job, through the real script: composition only (--cfg job), no training.
    result = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "r2dreamer_dmc.py"), "preset=cpu_demo", "--cfg", "job"],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
        env={**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"},
    )
    job = yaml.safe_load(result.stdout)
    model, train = configs_from_dict(job, run_dir="/tmp/run")
    assert (train.env.task, train.train.steps, train.env.action_repeat, model.size, model.encoder) == (
        "cartpole_swingup",
        30_000,
        4,
        "tiny",
        "torchrl",
    )
    assert (train.eval.random_baseline, train.eval.final_episodes, train.train.mixed_precision) == (True, 10, "auto")
