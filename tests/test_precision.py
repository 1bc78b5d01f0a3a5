"""train.mixed_precision: the rule (auto / true / false), its warning, and what the learner then computes in."""

from __future__ import annotations

import warnings

import pytest
import torch

import torchrl_r2.precision as precision
from torchrl_r2 import R2DreamerConfig, make_agent, make_sample
from torchrl_r2.precision import PrecisionChoice, native_bf16, resolve_mixed_precision
from torchrl_r2.training import RunConfig, RunEnvSettings, TrainSettings


def _no_bf16(device):
    return False, "CPU AVX2, AVX512-BF16 no, AMX no"


def _bf16(device):
    return True, "CPU AVX512, AVX512-BF16 yes, AMX yes"


@pytest.fixture(autouse=True)
def _fresh_warning_state(monkeypatch):
    monkeypatch.setattr(precision, "_WARNED", set())


class TestRule:
    def test_auto_follows_the_probe(self):
        off = resolve_mixed_precision("auto", "cpu", probe=_no_bf16)
        on = resolve_mixed_precision("auto", "cpu", probe=_bf16)
        assert (off.mixed_precision, off.dtype, off.native_bf16) == (False, "float32", False)
        assert (on.mixed_precision, on.dtype, on.native_bf16) == (True, "bfloat16", True)
        assert off.reason.startswith("auto: no native bf16") and "AVX2" in off.reason
        assert on.reason.startswith("auto: native bf16") and "bf16 autocast" in on.reason

    def test_false_is_float32_whatever_the_device(self):
        for probe in (_bf16, _no_bf16):
            choice = resolve_mixed_precision(False, "cpu", probe=probe)
            assert (choice.setting, choice.mixed_precision) == ("false", False)

    def test_true_without_native_bf16_runs_bf16_and_warns_once(self):
        with pytest.warns(RuntimeWarning, match=r"24-35x slower"):
            choice = resolve_mixed_precision(True, "cpu", probe=_no_bf16)
        assert (choice.setting, choice.mixed_precision, choice.native_bf16) == ("true", True, False)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            resolve_mixed_precision(True, "cpu", probe=_no_bf16)  # once per process and device

    def test_true_with_native_bf16_does_not_warn(self):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert resolve_mixed_precision(True, "cpu", probe=_bf16).mixed_precision

    @pytest.mark.parametrize("bad", ["yes", 1, 0.0, None])
    def test_unknown_settings_are_refused(self, bad):
        with pytest.raises(ValueError, match="train.mixed_precision"):
            resolve_mixed_precision(bad, "cpu", probe=_bf16)
        with pytest.raises((TypeError, ValueError), match="mixed_precision"):
            RunConfig(env=RunEnvSettings(task="cartpole_swingup"), train=TrainSettings(mixed_precision=bad))

    def test_auto_is_the_run_default(self):
        assert RunConfig(env=RunEnvSettings(task="cartpole_swingup")).train.mixed_precision == "auto"

    def test_the_record_is_plain_data(self):
        record = resolve_mixed_precision("auto", "cpu", probe=_no_bf16).as_dict()
        assert record == {
            "setting": "auto",
            "mixed_precision": False,
            "native_bf16": False,
            "dtype": "float32",
            "reason": record["reason"],
        }
        assert isinstance(record["reason"], str)


class TestProbe:
    def test_the_cpu_probe_agrees_with_the_instruction_sets(self):
        native, found = native_bf16("cpu")
        assert found.startswith("CPU " + torch.backends.cpu.get_cpu_capability())
        if native:  # oneDNN's bf16 path and native instructions together
            assert torch.ops.mkldnn._is_mkldnn_bf16_supported()
        if not torch.ops.mkldnn._is_mkldnn_bf16_supported():
            assert not native

    def test_other_devices_say_no(self):
        assert native_bf16("meta") == (False, "device type 'meta'")

    def test_the_default_probe_is_looked_up_at_call_time(self, monkeypatch):
        monkeypatch.setattr(precision, "native_bf16", _bf16)
        assert resolve_mixed_precision("auto", "cpu").mixed_precision


def _activation_dtype(mixed_precision: bool) -> torch.dtype:
    """The dtype of the reward head's first linear output inside one learner update."""
    config = R2DreamerConfig(size="tiny", imagination_horizon=2)
    agent = make_agent(config, action_dim=1, mixed_precision=mixed_precision)
    linear = next(m for m in agent.nets.reward.modules() if isinstance(m, torch.nn.Linear))
    seen = []
    handle = linear.register_forward_hook(lambda module, args, output: seen.append(output.dtype))
    try:
        metrics = agent.update(make_sample(config, action_dim=1, batch=2, length=3))
    finally:
        handle.remove()
    assert seen and metrics["loss_model_reward"].dtype == torch.float32
    return seen[0]


class TestLearnerDtype:
    def test_an_activation_inside_the_loss_is_bf16_under_mixed_precision(self):
        assert _activation_dtype(True) == torch.bfloat16

    def test_auto_without_native_bf16_keeps_activations_float32(self, monkeypatch):
        monkeypatch.setattr(precision, "native_bf16", _no_bf16)
        choice = resolve_mixed_precision("auto", "cpu")
        assert isinstance(choice, PrecisionChoice) and not choice.mixed_precision
        assert _activation_dtype(choice.mixed_precision) == torch.float32

    @pytest.mark.parametrize("native", [True, False])
    def test_make_agent_takes_auto(self, monkeypatch, native):
        monkeypatch.setattr(precision, "native_bf16", lambda device: (native, "stubbed"))
        agent = make_agent(R2DreamerConfig(size="tiny"), action_dim=1, mixed_precision="auto")
        assert agent.stepper.mixed_precision is native
