"""Bad input gets one clear error: a catalogue over the public API and property-based fuzzing.

Every catalogue case names the error type and a pattern that must contain the
offending key or option and what came (``got ...``). The fuzz tests draw random
shapes and dtypes for the public losses and random single corruptions of a
learner batch; each draw must either give a finite scalar loss or raise
``ValueError`` / ``TypeError`` / ``KeyError`` naming what was wrong. Any other
exception (a ``RuntimeError`` from deep inside torch, an ``AttributeError``)
fails the test.
"""

from __future__ import annotations

import functools
import os

import pytest
import torch
from hypothesis import HealthCheck, Phase, event, example, given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from torchrl_r2 import DreamerNets, R2DreamerConfig, make_agent, make_sample, make_world_model
from torchrl_r2.modules import DreamerV3ContinuousActor, Projector, ProprioEncoder, ReferenceImageEncoder
from torchrl_r2.objectives import BarlowTwinsLoss, BarlowTwinsWorldModelLoss, barlow_twins_loss
from torchrl_r2.training import RunConfig, RunEnvSettings
from torchrl_r2.training.guard import NonFiniteGuard
from torchrl_r2.training.run_config import check_device, configs_from_dict
from torchrl_r2.validation import entry_name

os.environ.setdefault("MUJOCO_GL", "egl")
A = 2
CLEAR_ERRORS = (ValueError, TypeError, KeyError)
# Derandomised: the same draws on every run of one hypothesis version (the draws change with the
# version, which constraints.txt pins; the explicit @example cases run whatever the draws), and
# without the "explain" phase, whose tracer trips a DeprecationWarning (an error under our pytest
# config) in this environment.
# TORCHRL_R2_FUZZ_EXAMPLES=2000 runs a longer, randomised search.
EXAMPLES = int(os.environ.get("TORCHRL_R2_FUZZ_EXAMPLES", "0"))
FUZZ = settings(
    max_examples=EXAMPLES or 60,
    deadline=None,
    derandomize=not EXAMPLES,
    database=None,
    phases=[Phase.explicit, Phase.reuse, Phase.generate, Phase.shrink],
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@functools.cache
def _config() -> R2DreamerConfig:
    return R2DreamerConfig(size="tiny", imagination_horizon=2, warmup_updates=0)


@functools.cache
def _agent():
    torch.manual_seed(0)
    return make_agent(_config(), action_dim=A)


@functools.cache
def _world_model_loss():
    return BarlowTwinsWorldModelLoss(make_world_model(_config(), action_dim=A))


def _sample(**changes) -> TensorDict:
    sample = make_sample(_config(), action_dim=A, batch=2, length=3, generator=torch.Generator().manual_seed(0))
    for key, change in changes.items():
        key = tuple(key.split(".")) if "." in key else key
        if change is None:
            del sample[key]
        else:
            sample.set(key, change(sample.get(key)))
    return sample


def _raises(call, *args, **kwargs):
    return lambda: call(*args, **kwargs)


def _wm(sample=None, **changes):
    return lambda: _world_model_loss()(sample() if sample else _sample(**changes))


def _update(sample=None, **changes):
    return lambda: _agent().update(sample() if sample else _sample(**changes))


def _imagine(**entries):
    return lambda: _agent().loss_module.actor_loss(TensorDict(entries, [4]))


def _model(**kw):
    return _raises(R2DreamerConfig, **kw)


def _train(overrides: dict):
    return _raises(RunConfig.from_overrides, overrides)


_float = st.sampled_from([torch.float16, torch.bfloat16, torch.float32, torch.float64])
_dtype = st.sampled_from(
    [
        torch.float16,
        torch.bfloat16,
        torch.float32,
        torch.float64,
        torch.int32,
        torch.int64,
        torch.uint8,
        torch.bool,
        torch.complex64,
    ]
)

CASES = {
    # R2DreamerConfig
    "model size": (_model(size="13M"), ValueError, r"size='13M' is unknown; choose one of \['100M'"),
    "model method": (_model(method="barlow"), ValueError, r"model.method='barlow' is unknown; choose one of"),
    "model encoder": (_model(encoder="resnet"), ValueError, r"encoder='resnet' is unknown"),
    "model lr nan": (_model(lr=float("nan")), ValueError, r"lr must be finite, got nan"),
    "model lr zero": (_model(lr=0.0), ValueError, r"lr must be > 0, got 0.0"),
    "model negative weight": (
        _model(method={"name": "r2dreamer", "lambda_barlow": -1.0}),
        ValueError,
        r"BarlowTwinsSettings.lambda_barlow must be >= 0, got -1.0",
    ),
    "model settings field": (
        _model(method={"name": "dreamerpro", "prototypes": 9}),
        TypeError,
        r"model.method \(dreamerpro\) has no field 'prototypes'; its fields are \['name', 'lambda_swav'",
    ),
    "model infinite weight": (
        _model(loss_weights={"loss_model_reward": float("inf")}),
        ValueError,
        r"model.loss_weights.loss_model_reward must be finite, got inf",
    ),
    "model float horizon": (_model(imagination_horizon=2.5), TypeError, r"imagination_horizon must be an int, got 2.5"),
    "model zero horizon": (_model(imagination_horizon=0), ValueError, r"imagination_horizon must be >= 1, got 0"),
    "model string number": (_model(lr="1e-4"), TypeError, r"lr must be a number, got '1e-4' \(str\)"),
    "model bool count": (_model(warmup_updates=True), TypeError, r"warmup_updates must be an int, got True"),
    "model empty mults": (_model(cnn_mults=()), TypeError, r"cnn_mults must be a non-empty tuple of ints, got \(\)"),
    "model zero mult": (_model(cnn_mults=(2, 0)), ValueError, r"cnn_mults entry must be >= 1, got 0"),
    "model lmbda": (_model(lmbda=1.5), ValueError, r"lmbda must be in \[0, 1\), got 1.5"),
    "model std order": (_model(actor_min_std=1.0), ValueError, r"actor_min_std < actor_max_std, got 1.0 and 1.0"),
    # RunConfig and the Hydra mapping
    "train steps string": (_train({"train.steps": "100"}), TypeError, r"^train.steps must be an int, got '100'"),
    "train batch_length": (_train({"train.batch_length": 1}), ValueError, r"^train.batch_length must be >= 2, got 1"),
    "train ratio nan": (
        _train({"train.train_ratio": float("nan")}),
        ValueError,
        r"^train.train_ratio must be finite, got nan",
    ),
    "train ratio zero": (_train({"train.train_ratio": 0}), ValueError, r"^train.train_ratio must be > 0, got 0"),
    "train time_limit": (
        _train({"env.time_limit": 1}),
        ValueError,
        r"^env.time_limit must be >= env.action_repeat \(2\) frames, got 1",
    ),
    "train device": (_train({"device": "gpu"}), ValueError, r"^device='gpu' is not a torch device"),
    "train float batch": (_train({"train.batch_size": 2.5}), TypeError, r"^train.batch_size must be an int, got 2.5"),
    "train bool flag": (_train({"env.from_pixels": "yes"}), TypeError, r"^env.from_pixels must be a bool, got 'yes'"),
    "train task type": (_train({"env.task": 3}), TypeError, r"^env.task must be a str, got 3"),
    "train empty task": (_train({"env.task": ""}), ValueError, r"^env.task must name an environment.*got ''"),
    "train bool count": (_train({"env.num_envs": True}), TypeError, r"^env.num_envs must be an int, got True"),
    "train shadow zero": (_train({"env.shadow_size": 0}), ValueError, r"^env.shadow_size must be >= 1, got 0"),
    "train shadow suite": (
        _train({"env.task": "atari_pong", "env.shadow_size": 512}),
        ValueError,
        r"^env.shadow_size applies to the suites that render a MuJoCo shadow map \(DeepMind Control",
    ),
    "train logger": (_train({"logger.backend": "mlflow"}), ValueError, r"^logger.backend='mlflow' is unknown; choose"),
    "train capacity": (_train({"train.replay_capacity": 10}), ValueError, r"^train.replay_capacity=10 cannot hold"),
    "train keep": (_train({"checkpoint.keep": 0}), ValueError, r"^checkpoint.keep must be >= 1, got 0"),
    "train skips": (
        _train({"train.max_nonfinite_skips": 0}),
        ValueError,
        r"^train.max_nonfinite_skips must be >= 1, got 0",
    ),
    "train threads": (_train({"threads": -1}), ValueError, r"^threads must be >= 0, got -1"),
    "train video_every": (_train({"eval.video_every": -1}), ValueError, r"^eval.video_every must be >= 0, got -1"),
    "train slices": (
        _train({"train.slices": "frames"}),
        ValueError,
        r"^train.slices='frames' is unknown; choose one of",
    ),
    "train replay device name": (
        _train({"train.replay_device": "gpu"}),
        ValueError,
        r"^train.replay_device='gpu' is not a torch device",
    ),
    "train replay device cpu learner": (
        _train({"train.replay_device": "cuda"}),
        ValueError,
        r"^train.replay_device='cuda' with device='cpu': replay lives on the CPU or",
    ),
    "train episode starts": (
        _train({"train.episode_starts": "zero"}),
        ValueError,
        r"^train.episode_starts='zero' is unknown",
    ),
    "train torchrl starts": (
        _train({"train.episode_starts": "torchrl"}),
        ValueError,
        r"^train.episode_starts='torchrl' .* use it with train.slices='episode' "
        r"\(got train.slices='stream'\)",
    ),
    "train short episodes": (
        _train({"train.slices": "episode", "env.time_limit": 40}),
        ValueError,
        r"^train.slices='episode' needs episodes of at least train.batch_length \+ 1 = 65 "
        r"frames; env.time_limit=40 at env.action_repeat=2 gives 21",
    ),
    "train random shift proprio": (
        _train({"train.random_shift": 3, "env.from_pixels": False}),
        ValueError,
        r"^train.random_shift=3 needs pixels",
    ),
    "hydra group": (_raises(configs_from_dict, {"oops": 1}), TypeError, r"unknown config entries \['oops'\]"),
    "hydra entry": (_raises(configs_from_dict, {"eval": {"often": 1}}), TypeError, r"eval.often"),
    "hydra renamed field": (
        _raises(configs_from_dict, {"train": {"steps": "1e5"}}),
        TypeError,
        r"^train.steps must be an int, got '1e5' \(str\).$",
    ),
    "hydra group entry": (
        _raises(configs_from_dict, {"train": {"num_envs": 2}}),
        TypeError,
        r"unknown config entry train.num_envs; expected \['batch_length'",
    ),
    # barlow_twins_loss
    "bt feature sizes": (
        _raises(barlow_twins_loss, torch.randn(4, 3), torch.randn(4, 5)),
        ValueError,
        r"same feature size D.*\(4, 3\) \(D=3\).*\(4, 5\) \(D=5\)",
    ),
    "bt one sample": (_raises(barlow_twins_loss, torch.randn(1, 3), torch.randn(1, 3)), ValueError, r"N >= 2.*N=1"),
    "bt no feature": (
        _raises(barlow_twins_loss, torch.randn(4, 0), torch.randn(4, 0)),
        ValueError,
        r"D >= 1.*\(4, 0\)",
    ),
    "bt sample counts": (
        _raises(barlow_twins_loss, torch.randn(4, 3), torch.randn(5, 3)),
        ValueError,
        r"same number of samples.*\(4, 3\).*\(5, 3\)",
    ),
    "bt scalar": (_raises(barlow_twins_loss, torch.tensor(1.0), torch.tensor(1.0)), ValueError, r"\[\.\.\., D\]; got"),
    "bt integers": (
        _raises(barlow_twins_loss, torch.ones(4, 3, dtype=torch.int64), torch.randn(4, 3)),
        TypeError,
        r"floating-point inputs; got projection torch.int64",
    ),
    "bt list": (
        _raises(barlow_twins_loss, [[1.0, 2.0]], torch.randn(1, 2)),
        TypeError,
        r"projection must be a torch.Tensor \[\.\.\., D\]; got list",
    ),
    "bt eps": (
        _raises(barlow_twins_loss, torch.randn(4, 3), torch.randn(4, 3), eps=float("nan")),
        ValueError,
        r"eps must be > 0, got nan",
    ),
    "bt alpha": (
        _raises(barlow_twins_loss, torch.randn(4, 3), torch.randn(4, 3), redundancy_weight=-1),
        ValueError,
        r"redundancy_weight must be >= 0, got -1",
    ),
    # BarlowTwinsLoss
    "BT loss key": (
        lambda: BarlowTwinsLoss()(TensorDict({"projection": torch.randn(4, 3)}, [4])),
        KeyError,
        r"the target key 'target' is missing.*projection",
    ),
    "BT loss nested value": (
        lambda: BarlowTwinsLoss()(TensorDict({"projection": torch.randn(4, 3), "target": {"a": torch.ones(4)}}, [4])),
        TypeError,
        r"the target key 'target' must hold a tensor \[\.\.\., D\]; got TensorDict",
    ),
    "BT loss eps": (_raises(BarlowTwinsLoss, eps=0), ValueError, r"eps must be > 0, got 0"),
    # BarlowTwinsWorldModelLoss
    "wm action missing": (_wm(action=None), KeyError, r"entry 'action' is missing; the input has"),
    "wm is_init missing": (_wm(is_init=None), KeyError, r"entry 'is_init' is missing"),
    "wm is_init float": (
        _wm(is_init=lambda x: x.float()),
        TypeError,
        r"entry 'is_init' must have dtype torch.bool; got torch.float32",
    ),
    "wm batch dims": (_wm(lambda: _sample()[:, 0]), ValueError, r"expects a \[B, T\] sample; got batch_size \(2,\)"),
    "wm state size": (
        _wm(state=lambda x: x[..., :5]),
        ValueError,
        r"entry 'state' must be \[2, 3, 128\]; got \[2, 3, 5\]",
    ),
    "wm action size": (
        _wm(action=lambda x: x[..., :1]),
        ValueError,
        r"entry 'action' must be \[2, 3, 2\]; got \[2, 3, 1\]",
    ),
    "wm belief dtype": (
        _wm(belief=lambda x: x.double()),
        TypeError,
        r"entry 'belief' must have dtype torch.float32; got torch.float64",
    ),
    "wm reward dtype": (
        _wm(**{"next.reward": lambda x: x.long()}),
        TypeError,
        r"\('next', 'reward'\) must be floating point; got torch.int64",
    ),
    "wm terminated dtype": (
        _wm(**{"next.terminated": lambda x: x.float()}),
        TypeError,
        r"\('next', 'terminated'\) must be a bool tensor; got torch.float32",
    ),
    "wm reward shape": (
        _wm(**{"next.reward": lambda x: x.expand(2, 3, 3).clone()}),
        ValueError,
        r"reward must be \[B, T, 1\] = \(2, 3, 1\); got \(2, 3, 3\)",
    ),
    "wm terminated missing": (
        _wm(**{"next.terminated": None, "next.done": None}),
        KeyError,
        r"\('next', 'terminated'\) and its fallback \('next', 'done'\) are both missing; one should be "
        r"written by the replay sample",
    ),
    "wm channels": (
        _wm(**{"next.pixels": lambda x: x[:, :, :1]}),
        ValueError,
        r"image must have shape \(\*batch, 3, H, W\), got \(2, 3, 1, 64, 64\)",
    ),
    "wm weight nan": (
        lambda: BarlowTwinsWorldModelLoss(_world_model_loss().world_model, lambda_barlow=float("nan")),
        ValueError,
        r"lambda_barlow must be finite, got nan",
    ),
    "wm unimix": (
        lambda: BarlowTwinsWorldModelLoss(_world_model_loss().world_model, unimix=1.0),
        ValueError,
        r"unimix must be in \[0, 1\), got 1.0",
    ),
    # ImaginationActorLoss
    "actor belief missing": (
        _imagine(state=torch.randn(4, 128)),
        KeyError,
        r"ImaginationActorLoss: entry 'belief' is missing; the input has 'state'",
    ),
    "actor state size": (
        _imagine(state=torch.randn(4, 5), belief=torch.randn(4, 256)),
        ValueError,
        r"ImaginationActorLoss: entry 'state' must be \[4, 128\]; got \[4, 5\]",
    ),
    # R2DreamerAgent.update
    "update not a tensordict": (
        lambda: _agent().update({"state": torch.zeros(2)}),
        TypeError,
        r"takes a TensorDict \[B, T\]; got dict",
    ),
    "update one step": (
        _update(lambda: make_sample(_config(), A, batch=2, length=1)),
        ValueError,
        r"T >= 2.*got batch_size \[2, 1\]",
    ),
    "update batch dims": (_update(lambda: _sample()[:, 0]), ValueError, r"\[B, T\] batch.*got batch_size \[2\]"),
    "update is_init missing": (_update(is_init=None), KeyError, r"R2DreamerAgent.update: entry 'is_init' is missing"),
    "update float pixels": (
        _update(**{"next.pixels": lambda x: x.float()}),
        TypeError,
        r"entry \('next', 'pixels'\) must have dtype torch.uint8; got torch.float32",
    ),
    "update image size": (
        _update(**{"next.pixels": lambda x: x[..., :32, :32].contiguous()}),
        ValueError,
        r"entry \('next', 'pixels'\) must be \[2, 3, 3, 64, 64\]; got \[2, 3, 3, 32, 32\]",
    ),
    "update action size": (
        _update(action=lambda x: x[..., :1]),
        ValueError,
        r"entry 'action' must be \[2, 3, 2\]; got \[2, 3, 1\]",
    ),
    "update done dtype": (
        _update(**{"next.done": lambda x: x.long()}),
        TypeError,
        r"entry \('next', 'done'\) must have dtype torch.bool; got torch.int64",
    ),
    "update device": (
        _update(lambda: _sample().to("meta")),
        ValueError,
        r"entry 'state' is on meta, the networks on cpu; move the input with .to\('cpu'\)",
    ),
    # modules
    "projector sizes": (
        lambda: Projector(4, 8, 2)(torch.zeros(3, 4), torch.zeros(3, 7)),
        ValueError,
        r"belief \[\.\.\., 8\]; got \(3, 4\) and \(3, 7\)",
    ),
    "actor features": (
        lambda: DreamerV3ContinuousActor(6, 2)(
            TensorDict({"state": torch.zeros(3, 4), "belief": torch.zeros(3, 3)}, [3])
        ),
        ValueError,
        r"concatenate to 7 features, but in_features=6",
    ),
    "encoder channels": (
        lambda: ReferenceImageEncoder(depth=2, mults=(1,))(torch.zeros(2, 1, 8, 8)),
        ValueError,
        r"image must have shape \(\*batch, 3, H, W\), got \(2, 1, 8, 8\)",
    ),
    "encoder size": (
        lambda: ReferenceImageEncoder(depth=2, mults=(1, 1))(torch.zeros(2, 3, 6, 6)),
        ValueError,
        r"divisible by 2 \*\* len\(mults\) = 4, got 6x6",
    ),
    "proprio size": (
        lambda: ProprioEncoder(5, units=4)(torch.zeros(2, 4)),
        ValueError,
        r"observations \[\.\.\., 5\]; got \(2, 4\)",
    ),
    "nets action_dim": (lambda: DreamerNets(_config(), 0), ValueError, r"action_dim must be a positive integer, got 0"),
    "nets observation": (
        lambda: DreamerNets(_config(), 2, (3, 64)),
        ValueError,
        r"observation_shape must be \(C, H, W\) for pixels or \(O,\) for vectors; got \(3, 64\)",
    ),
    # training helpers
    "guard limit": (_raises(NonFiniteGuard, 0), ValueError, r"max_consecutive_skips must be >= 1, got 0"),
}
if not torch.cuda.is_available():
    CASES["cuda missing"] = (
        _raises(check_device, "cuda:1"),
        ValueError,
        r"device='cuda:1', but this machine has 0 CUDA",
    )


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_gets_one_clear_error(name):
    call, error, pattern = CASES[name]
    with pytest.raises(error, match=pattern):
        call()


class TestEnvInputs:
    def test_unknown_task_lists_the_valid_ones_before_any_env_is_built(self, tmp_path):
        pytest.importorskip("dm_control")
        import torchrl  # noqa: F401  (torchrl before dm_control)

        from torchrl_r2.training import Trainer

        with pytest.raises(
            ValueError, match=r"task 'walker_wlak' is in no suite .*DeepMind Control task .*walker_walk"
        ):
            Trainer(
                R2DreamerConfig(size="tiny"),
                RunConfig(env=RunEnvSettings(task="walker_wlak"), run_dir=str(tmp_path), progress=False),
            )

    def test_fault_wrapper_and_primer_arguments(self):
        pytest.importorskip("dm_control")
        from torchrl_r2.envs import FaultTolerantEnv, add_state_primer, make_env

        with pytest.raises(ValueError, match=r"state_dim must be a positive int; got 0"):
            add_state_primer(make_env("cartpole_balance", from_pixels=False), 0, 4, 1)
        with pytest.raises(TypeError, match=r"max_consecutive_faults must be an int, got 1.5"):
            FaultTolerantEnv(lambda: None, max_consecutive_faults=1.5)
        with pytest.raises(ValueError, match=r"image_size must be a positive int; got 0"):
            make_env("cartpole_balance", image_size=0)


def _tensor(shape, dtype) -> torch.Tensor:
    if dtype == torch.bool:
        return torch.rand(shape) > 0.5
    if dtype.is_floating_point or dtype.is_complex:
        return torch.randn(shape, dtype=dtype)
    return torch.randint(0, 5, shape, dtype=dtype)


_shape = st.lists(st.integers(0, 4), min_size=0, max_size=4).map(tuple)


@FUZZ
@given(projection_shape=_shape, target_shape=_shape, projection_dtype=_dtype, target_dtype=_dtype)
def test_fuzz_barlow_twins_loss(projection_shape, target_shape, projection_dtype, target_dtype):
    projection, target = _tensor(projection_shape, projection_dtype), _tensor(target_shape, target_dtype)
    try:
        loss = barlow_twins_loss(projection, target)
    except CLEAR_ERRORS as error:
        assert str(error).startswith("barlow_twins_loss") and "got" in str(error), str(error)
        event(f"refused: {type(error).__name__}")
        return
    event("accepted")
    assert loss.shape == () and loss.is_floating_point() and torch.isfinite(loss)
    assert projection.ndim >= 1 and projection.shape[-1] == target.shape[-1] and projection.numel() == target.numel()


@FUZZ
@given(
    batch=st.lists(st.integers(1, 4), min_size=0, max_size=3).map(tuple),
    feature=st.integers(1, 5),
    target_feature=st.integers(0, 6),
    dtype=_float,
    target_dtype=_dtype,
    drop=st.sampled_from([None, "projection", "target"]),
)
def test_fuzz_barlow_twins_module(batch, feature, target_feature, dtype, target_dtype, drop):
    data = {"projection": _tensor((*batch, feature), dtype), "target": _tensor((*batch, target_feature), target_dtype)}
    if drop:
        del data[drop]
    try:
        out = BarlowTwinsLoss()(TensorDict(data, batch))
    except CLEAR_ERRORS as error:
        message = str(error)
        assert "BarlowTwinsLoss" in message or "barlow_twins_loss" in message, message
        assert "got" in message or "it has" in message, message
        event(f"refused: {type(error).__name__}")
        return
    event("accepted")
    assert out["loss_barlow_twins"].shape == () and torch.isfinite(out["loss_barlow_twins"])


# Single corruptions of a learner batch: (key, change). Every one changes the key's
# trailing shape or its dtype to something the networks cannot take.
_ENTRIES = [
    "state",
    "belief",
    "action",
    "is_init",
    ("next", "pixels"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
]


def _corrupt(value: torch.Tensor, kind: str, dtype: torch.dtype, size: int) -> torch.Tensor | None:
    if kind == "drop":
        return None
    if kind == "extra dim":
        return value.unsqueeze(-1).expand(*value.shape, size + 2).clone()
    if kind == "last size":
        return _tensor((*value.shape[:-1], value.shape[-1] + size), value.dtype)
    return value.to(dtype) if dtype != value.dtype else None


def _accepted(key, value: torch.Tensor | None, original: torch.Tensor, target: str) -> bool:
    """Whether a corruption keeps the meaning for ``target`` (so it must be accepted)."""
    if target == "world model loss" and key == ("next", "done"):
        return True  # read only when terminated is missing
    if target == "world model loss" and key == ("next", "terminated") and value is None:
        return True  # a missing terminated falls back to done, as in TorchRL's DreamerV3ModelLoss
    if value is None or value.shape != original.shape:
        return False
    floats = {"agent": [("next", "reward")], "world model loss": [("next", "reward"), ("next", "pixels")]}[target]
    return key in floats and value.dtype.is_floating_point


@settings(FUZZ, max_examples=EXAMPLES or 80)
# Cases that every run meets, whatever the draws: the done fallback and its limits.
@example(key=("next", "terminated"), kind="drop", dtype=torch.float16, size=1, target="world model loss")
@example(key=("next", "terminated"), kind="drop", dtype=torch.float16, size=1, target="agent")
@example(key=("next", "terminated"), kind="dtype", dtype=torch.float32, size=1, target="world model loss")
@example(key=("next", "done"), kind="drop", dtype=torch.float16, size=1, target="world model loss")
@given(
    key=st.sampled_from(_ENTRIES),
    kind=st.sampled_from(["drop", "extra dim", "last size", "dtype"]),
    dtype=_dtype,
    size=st.integers(1, 3),
    target=st.sampled_from(["agent", "world model loss"]),
)
def test_fuzz_learner_batches(key, kind, dtype, size, target):
    sample = _sample()
    original = sample.get(key)
    value = _corrupt(original, kind, dtype, size)
    if kind == "dtype" and value is None:
        return  # the same dtype: no corruption
    accepted = _accepted(key, value, original, target)
    if value is None:
        del sample[key]
    else:
        sample.set(key, value)
    call = _agent().update if target == "agent" else _world_model_loss()
    try:
        call(sample)
    except CLEAR_ERRORS as error:
        message = str(error)
        name = key[-1] if isinstance(key, tuple) else key
        assert not accepted, f"{entry_name(key)} {kind} {value.dtype if value is not None else ''}: {message}"
        assert name in message or (name == "pixels" and "image" in message), message
        assert "got" in message or "missing" in message, message
        event(f"refused: {type(error).__name__}")
        return
    event("accepted")
    assert accepted, f"{entry_name(key)} {kind} {dtype} was accepted by the {target}"
