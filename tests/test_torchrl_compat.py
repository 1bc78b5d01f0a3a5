"""What ``torchrl_r2/_torchrl_compat.py`` relies on in TorchRL 0.14.1: the private names, their signatures, their use.

A TorchRL upgrade that breaks one of these fails here, naming the private name, before it fails
somewhere deep in the learner. Each test pins one thing the compatibility module (or, through
it, a subclass of ours) depends on: that the name exists, takes these arguments, and is the
hook TorchRL's public method really calls.
"""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase, ParallelEnv
from torchrl.envs.transforms import Transform
from torchrl.modules import DreamerV3ImageEncoder, DreamerV3MLP, RSSMPosteriorV3, RSSMPriorV3, RSSMRolloutV3
from torchrl.modules.models import model_based
from torchrl.trainers.algorithms import DreamerV3OptimizationStepper

from torchrl_r2 import _torchrl_compat as compat


def _parameters(function) -> list[str]:
    return [name for name in inspect.signature(function).parameters if name != "self"]


def _prior(**kwargs):
    return RSSMPriorV3(
        action_shape=(2,),
        action_dim=2,
        hidden_dim=8,
        rnn_hidden_dim=8,
        num_categoricals=2,
        num_classes=4,
        recurrent_model="block_gru",
        num_blocks=2,
        **kwargs,
    )


def _posterior():
    return RSSMPosteriorV3(hidden_dim=8, num_categoricals=2, num_classes=4, rnn_hidden_dim=8, obs_embed_dim=6)


class TestCalledNames:
    def test_rms_norm_function(self):
        assert _parameters(model_based._dreamer_v3_rms_norm) == ["value", "weight", "eps"]
        x, w = torch.randn(3, 8, dtype=torch.bfloat16), torch.rand(8)
        out = compat.dreamer_v3_rms_norm(x, w, 1e-4)
        assert out.dtype == torch.bfloat16  # computed in float32, returned in the input's dtype
        torch.testing.assert_close(out.float(), F.rms_norm(x.float(), (8,), w, 1e-4), rtol=1e-2, atol=1e-2)

    def test_norm_classes_are_what_the_mlps_and_cnns_hold(self):
        mlp_norms = [
            m for m in DreamerV3MLP(4, 2, num_cells=8, depth=2).modules() if isinstance(m, compat.TORCHRL_RMS_NORM)
        ]
        cnn = DreamerV3ImageEncoder(in_channels=3, depth=4, mults=(1, 2), kernel_size=3)
        cnn_norms = [m for m in cnn.modules() if isinstance(m, compat.TORCHRL_CHANNEL_RMS_NORM)]
        assert len(mlp_norms) == 2 and cnn_norms
        for norm in (*mlp_norms, *cnn_norms):  # what use_fast_rms_norm copies
            assert isinstance(norm.weight, torch.nn.Parameter) and isinstance(norm.eps, float)

    def test_block_linear_layout(self):
        rnn = _prior().rnn
        layers = list(rnn.hidden_layers)
        assert isinstance(rnn.gates, compat.TORCHRL_BLOCK_LINEAR)
        assert all(isinstance(layer, compat.TORCHRL_BLOCK_LINEAR) for layer in layers[::3])  # [linear, norm, act] x L
        assert rnn.gates.weight.shape == (2, rnn.gates.weight.shape[1], rnn.gates.weight.shape[2])  # [blocks, in, out]
        assert rnn.gates.num_blocks == rnn.num_blocks == 2 and rnn.gates.bias is not None
        for name in ("action_projection", "belief_projection", "state_projection"):
            assert isinstance(getattr(rnn, name), torch.nn.Module), name

    def test_parallel_env_keeps_its_workers(self):
        assert "self._workers = []" in inspect.getsource(ParallelEnv)
        assert compat.parallel_env_workers(torch.nn.Module()) == []


class TestRSSMHooks:
    def test_prior_steps(self):
        assert _parameters(RSSMPriorV3._belief_and_logits) == ["state", "belief", "action"]
        assert _parameters(RSSMPriorV3._update_belief) == ["state", "belief", "action"]
        calls = []

        class Counting(compat.RSSMPriorHooks):
            def update_belief(self, state, belief, action):
                calls.append(1)
                return super().update_belief(state, belief, action)

        prior = Counting(
            action_shape=(2,), action_dim=2, hidden_dim=8, rnn_hidden_dim=8, num_categoricals=2, num_classes=4
        )
        logits, belief = prior.belief_and_logits(torch.zeros(3, 8), torch.zeros(3, 8), torch.zeros(3, 2))
        assert calls == [1] and logits.shape == (3, 2, 4) and belief.shape == (3, 8)

    def test_posterior_logits(self):
        assert _parameters(RSSMPosteriorV3._logits) == ["belief", "obs_embedding"]
        posterior = type("Posterior", (compat.RSSMPosteriorHooks,), {})(
            hidden_dim=8, num_categoricals=2, num_classes=4, rnn_hidden_dim=8, obs_embed_dim=6
        )
        assert posterior.raw_logits(torch.zeros(3, 8), torch.zeros(3, 6)).shape == (3, 2, 4)

    def test_rollout_hooks(self):
        assert _parameters(RSSMRolloutV3._check_fast_path) == []
        assert _parameters(RSSMRolloutV3._loop) == ["state", "belief", "action", "embedding", "reset"]
        assert _parameters(RSSMRolloutV3._scan) == ["state", "belief", "action", "embedding", "reset", "unroll"]
        assert _parameters(RSSMRolloutV3._step) == ["state", "belief", "action_t", "embedding_t", "reset_t"]
        calls = []

        class Counting(compat.RSSMRolloutHooks):
            def takes_tensor_path(self):
                calls.append("check")
                return super().takes_tensor_path()

            def loop(self, *args):
                calls.append("loop")
                return super().loop(*args)

        prior = TensorDictModule(
            _prior(),
            in_keys=["state", "belief", "action"],
            out_keys=[("next", "prior_logits"), ("next", "state"), ("next", "belief")],
        )
        posterior = TensorDictModule(
            _posterior(),
            in_keys=[("next", "belief"), ("next", "encoded_latents")],
            out_keys=[("next", "posterior_logits"), ("next", "state")],
        )
        rollout = Counting(prior, posterior)
        assert calls == ["check"] and rollout.tensor_path  # asked once, in __init__; TorchRL's own modules
        assert rollout.compiled_step is None  # until compile_rollout("step")
        td = TensorDict(
            {
                "state": torch.zeros(2, 3, 8),
                "belief": torch.zeros(2, 3, 8),
                "action": torch.zeros(2, 3, 2),
                "is_init": torch.zeros(2, 3, 1, dtype=torch.bool),
                "next": {"encoded_latents": torch.randn(2, 3, 6)},
            },
            [2, 3],
        )
        assert rollout(td)["next", "state"].shape == (2, 3, 8) and calls == ["check", "loop"]
        step = rollout.torchrl_step(
            torch.zeros(2, 8),
            torch.zeros(2, 8),
            torch.zeros(2, 2),
            torch.zeros(2, 6),
            torch.zeros(2, 1, dtype=torch.bool),
        )
        assert len(step) == 6  # masked state, masked belief, action, prior logits, belief, posterior logits


class TestStepperHook:
    def test_step_runs_forward_backward(self):
        assert _parameters(DreamerV3OptimizationStepper._forward_backward) == ["sample"]
        assert "self._train_step = self._forward_backward" in inspect.getsource(DreamerV3OptimizationStepper)
        from torchrl_r2 import R2DreamerConfig, make_agent, make_sample

        calls = []
        config = R2DreamerConfig(size="tiny", imagination_horizon=2)
        agent = make_agent(config, action_dim=1)
        forward_backward = agent.stepper.forward_backward
        agent.stepper.forward_backward = lambda sample: calls.append(1) or forward_backward(sample)
        agent.update(make_sample(config, 1, batch=2, length=3))
        assert calls == [1]


class _Env(compat.EnvHooks):
    def __init__(self):
        super().__init__(batch_size=())
        self.calls = []
        self.observation_spec = Composite(observation=Unbounded((1,)))
        self.action_spec = Bounded(-1.0, 1.0, shape=(1,))
        self.reward_spec = Unbounded((1,))

    def reset_env(self, tensordict=None, **kwargs):
        self.calls.append("reset")
        return TensorDict(
            {
                "observation": torch.zeros(1),
                "done": torch.zeros(1, dtype=torch.bool),
                "terminated": torch.zeros(1, dtype=torch.bool),
            }
        )

    def step_env(self, tensordict):
        self.calls.append("step")
        return TensorDict(
            {
                "observation": torch.ones(1),
                "reward": torch.zeros(1),
                "done": torch.zeros(1, dtype=torch.bool),
                "terminated": torch.zeros(1, dtype=torch.bool),
            }
        )

    def seed_env(self, seed):
        self.calls.append(("seed", seed))


class TestEnvAndTransformHooks:
    def test_env_hooks(self):
        assert _parameters(EnvBase._reset) == ["tensordict", "kwargs"]
        assert _parameters(EnvBase._step) == ["tensordict"]
        assert _parameters(EnvBase._set_seed) == ["seed"]
        env = _Env()
        env.set_seed(3)
        env.rand_step(env.reset())
        assert env.calls == [("seed", 3), "reset", "step"]

    def test_transform_hooks(self):
        assert _parameters(Transform._apply_transform) == ["obs"]
        assert _parameters(Transform._inv_apply_transform) == ["state"]

        class Double(compat.TransformHooks):
            def apply_to(self, value):
                return 2 * value

            def invert(self, value):
                return value / 2

        transform = Double(in_keys=["x"], out_keys=["x"], in_keys_inv=["y"], out_keys_inv=["y"])
        assert transform(TensorDict(x=torch.ones(1)))["x"].item() == 2.0
        assert transform.inv(TensorDict(y=torch.ones(1)))["y"].item() == 0.5
        identity = compat.TransformHooks(in_keys_inv=["y"], out_keys_inv=["y"])  # TorchRL's default inverse: identity
        assert identity.inv(TensorDict(y=torch.ones(1)))["y"].item() == 1.0


#: TorchRL's private names that the package uses, all through the compatibility module.
PRIVATE = {
    "_DreamerV3RMSNorm",
    "_DreamerV3ChannelRMSNorm",
    "_DreamerV3BlockLinear",
    "_dreamer_v3_rms_norm",
    "_belief_and_logits",
    "_logits",
    "_update_belief",
    "_check_fast_path",
    "_loop",
    "_scan",
    "_step",
    "_step_fn",
    "_fast_path",
    "_forward_backward",
    "_reset",
    "_set_seed",
    "_apply_transform",
    "_inv_apply_transform",
    "_workers",
}


def _names_used(tree: ast.AST) -> set[str]:
    """Attributes read, methods defined, names imported and strings (``getattr(x, "_workers")``) of a module."""
    used = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            used.add(node.attr)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            used.add(node.name)
        elif isinstance(node, ast.ImportFrom):
            used.update(alias.name for alias in node.names)
            used.update((node.module or "").split("."))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value.isidentifier():
            used.add(node.value)
    return used


def test_no_private_torchrl_name_outside_the_compat_module():
    root = Path(compat.__file__).parent
    found = {}
    for path in sorted(root.rglob("*.py")):
        if path.name != "_torchrl_compat.py":
            names = _names_used(ast.parse(path.read_text())) & PRIVATE
            if names:
                found[str(path.relative_to(root))] = sorted(names)
    assert found == {}
