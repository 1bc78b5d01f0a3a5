"""Regional compilation (``compile_update="regional"``): per-step cells compiled once, same maths as eager."""

import pytest
import torch
from torch._dynamo.testing import CompileCounterWithBackend
from torchrl.data import OneHot

from torchrl_r2 import R2DreamerConfig, make_agent, make_sample
from torchrl_r2.cells import COMPILE_MODES, get_cell, resolve_compile_mode, set_cell
from torchrl_r2.modules.block_gru import block_gru_action_features
from torchrl_r2.regional_compile import compile_cell, compile_cells, find_cells
from torchrl_r2.training import RunConfig, TrainSettings

_LENGTH, _HORIZON = 5, 3
# Dynamo probes ``.grad`` of the non-leaf inputs while tracing; the suite turns that warning into an error.
pytestmark = pytest.mark.filterwarnings("ignore:The .grad attribute of a Tensor that is not a leaf:UserWarning")


def _losses(metrics):
    return {k: v for k, v in metrics.items() if isinstance(k, str) and k.startswith("loss_")}


def _agent_and_sample(action_spec=None, compile_update=False):
    config = R2DreamerConfig(size="tiny", imagination_horizon=_HORIZON, warmup_updates=0)
    action_dim = None if action_spec is not None else 2
    torch.manual_seed(0)
    agent = make_agent(config, action_dim, action_spec=action_spec, compile_update=compile_update)
    sample = make_sample(
        config, action_dim, action_spec=action_spec, batch=2, length=_LENGTH, generator=torch.Generator().manual_seed(1)
    )
    return agent, sample


def test_resolve_compile_mode():
    assert [resolve_compile_mode(m) for m in COMPILE_MODES] == list(COMPILE_MODES)
    assert resolve_compile_mode(True) == "full" and resolve_compile_mode(False) == "off"
    with pytest.raises(ValueError, match=r"train\.compile must be one of .*'regional'.*got 'fast'"):
        resolve_compile_mode("fast", "train.compile")
    with pytest.raises(ValueError, match="compile_update must be one of"):
        make_agent(R2DreamerConfig(size="tiny"), action_dim=1, compile_update="yes")


def test_train_config_compile_setting():
    assert RunConfig().train.compile == "off"
    assert TrainSettings(compile=True).compile == "full"
    assert TrainSettings(compile="regional").compile == "regional"
    with pytest.raises(ValueError, match=r"train\.compile must be one of"):
        TrainSettings(compile="cells")


@pytest.mark.parametrize("action_spec", [None, OneHot(3)], ids=["continuous", "onehot"])
def test_cells_compile_once_and_match_eager(action_spec):
    """Each cell is one graph (fullgraph), compiled once and reused for every t and every update."""
    torch._dynamo.reset()
    eager, sample = _agent_and_sample(action_spec)
    regional, _ = _agent_and_sample(action_spec)
    counter = CompileCounterWithBackend("aot_eager")  # counts compiled frames; cheap backend
    cells = compile_cells(regional.loss_module, backend=counter, fullgraph=True)
    rollout, actor_loss, *norms = cells
    # The reference encoder's four stages: each channel norm with its SiLU, fused into one cell.
    assert [type(m).__name__ for m in norms] == ["ChannelRMSNorm"] * 4
    assert all(isinstance(m.activation, torch.nn.SiLU) for m in norms)
    calls = {"posterior": 0, "imagine": 0}
    for name, owner, step in (("posterior", rollout, "posterior_step"), ("imagine", actor_loss, "imagine_step")):
        compiled = get_cell(owner, step)

        def counted(*args, _compiled=compiled, _name=name):
            calls[_name] += 1
            return _compiled(*args)

        set_cell(owner, step, counted)
    for update in range(2):
        torch.manual_seed(10 + update)
        expected = _losses(eager.update(sample))
        torch.manual_seed(10 + update)
        got = _losses(regional.update(sample))
        assert expected.keys() == got.keys()
        for key in expected:
            torch.testing.assert_close(got[key], expected[key], rtol=1e-5, atol=1e-6, msg=key)
    # Six graphs in all (posterior step, imagination step, four norm-activation cells), though the
    # cells ran (T-1), H and once per update each.
    assert counter.frame_count == 2 + len(norms)
    assert calls == {"posterior": 2 * (_LENGTH - 1), "imagine": 2 * _HORIZON}
    for p_eager, p_regional in zip(eager.loss_module.parameters(), regional.loss_module.parameters()):
        torch.testing.assert_close(p_regional, p_eager, rtol=1e-5, atol=1e-6)


def test_eager_default_has_no_cells():
    agent, _ = _agent_and_sample()
    rollout, actor_loss = find_cells(agent.loss_module)
    assert get_cell(rollout, "posterior_step") is None and get_cell(actor_loss, "imagine_step") is None
    with pytest.raises(ValueError, match="nothing to compile"):
        compile_cells(torch.nn.Linear(1, 1))
    with pytest.raises(TypeError, match="Linear has no compilable step"):
        compile_cell(torch.nn.Linear(1, 1))


def test_a_copied_or_pickled_owner_runs_the_eager_step():
    """A cell cannot leave its process: a deep copy or a pickle of its owner carries no cell.

    (The async collector's policy is such a pickle.)
    """
    import copy
    import pickle

    layer = torch.nn.Linear(2, 2)
    set_cell(layer, "forward", lambda x: x)  # a lambda: pickling it would fail if the cell travelled
    assert get_cell(layer, "forward") is not None
    for copied in (copy.deepcopy(layer), pickle.loads(pickle.dumps(layer))):
        assert get_cell(copied, "forward") is None
        torch.testing.assert_close(copied.weight, layer.weight)


def test_inductor_compiles_a_tiny_cell_like_eager():
    """The default suite's Inductor check: a C++-compiled fused norm cell, forward and backward, equals eager.

    It runs TorchInductor's real CPU path (a C++ compiler, the generated kernels), which the
    ``aot_eager`` tests above do not; the full cells are checked in the slow test below.
    """
    from torchrl_r2.modules.rms_norm import ChannelRMSNorm

    torch._dynamo.reset()
    norm = ChannelRMSNorm(4, activation=torch.nn.SiLU())
    with torch.no_grad():
        norm.weight.uniform_(0.5, 1.5, generator=torch.Generator().manual_seed(0))
    maps = torch.randn(2, 4, 6, 6, generator=torch.Generator().manual_seed(1)).requires_grad_()
    expected = norm.normalise(maps)
    (grad_e, weight_e) = torch.autograd.grad(expected.square().sum(), (maps, norm.weight))
    counter = CompileCounterWithBackend("inductor")
    compile_cell(norm, backend=counter, dynamic=False)
    got = norm(maps)  # gradients on: the compiled cell
    (grad_g, weight_g) = torch.autograd.grad(got.square().sum(), (maps, norm.weight))
    assert counter.frame_count == 1
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(grad_g, grad_e, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(weight_g, weight_e, rtol=1e-4, atol=1e-5)


@pytest.mark.slow
def test_inductor_cells_match_eager_cells():
    """Inductor's compiled cells give the eager cells' outputs on the same inputs (about 2 minutes on CPU)."""
    torch._dynamo.reset()
    agent, sample = _agent_and_sample(compile_update="regional")
    rollout, actor_loss = find_cells(agent.loss_module)
    nets = agent.nets
    generator = torch.Generator().manual_seed(3)
    n = 4
    state = torch.randn(n, nets.state_dim, generator=generator).requires_grad_()
    belief = torch.randn(n, nets.belief_dim, generator=generator).requires_grad_()
    keep = (torch.rand(n, 1, generator=generator) > 0.3).float()
    prior, posterior = rollout.rssm_prior.module, rollout.rssm_posterior.module
    hidden = posterior.obs_rnn_to_post_projector[0].out_features
    features = block_gru_action_features(prior.rnn, torch.rand(n, 2, generator=generator) * 2 - 1).detach()
    part = torch.randn(n, hidden, generator=generator)
    noise = posterior.draw_noise((n, posterior.num_categoricals, posterior.num_classes), torch.device("cpu"))
    inputs = (state, belief, keep, features, part, noise)
    expected = rollout.posterior_step(*inputs)
    got = get_cell(rollout, "posterior_step")(*inputs)
    for e, g in zip(expected, got):
        torch.testing.assert_close(g, e, rtol=1e-5, atol=1e-5)
    grads_e = torch.autograd.grad(sum(x.square().sum() for x in expected), (state, belief))
    grads_g = torch.autograd.grad(sum(x.square().sum() for x in got), (state, belief))
    for e, g in zip(grads_e, grads_g):
        torch.testing.assert_close(g, e, rtol=1e-4, atol=1e-5)
    with torch._inductor.config.patch(fallback_random=True):
        torch.manual_seed(5)
        expected = actor_loss.imagine_step(state.detach(), belief.detach())
        torch.manual_seed(5)
        got = get_cell(actor_loss, "imagine_step")(state.detach(), belief.detach())
    for e, g in zip(expected, got):
        torch.testing.assert_close(g, e, rtol=1e-5, atol=1e-5)


def test_missing_cpu_compiler_is_one_clear_error():
    # TorchInductor's own patch: pytest's monkeypatch undoes a setattr on the config's proxy with
    # delattr (pytest >= 9.2 finds no instance attribute), which hides the entry for every later test.
    with torch._inductor.config.patch({"cpp.cxx": ("no-such-cxx-compiler",)}):
        with pytest.raises(RuntimeError, match=r"train\.compile='regional' on CPU needs a C\+\+ compiler.*no-such-cxx"):
            make_agent(R2DreamerConfig(size="tiny"), action_dim=1, compile_update="regional")


def test_the_compiler_check_reads_a_hidden_entry_as_inductors_default():
    """A deleted ``cpp.cxx`` (what monkeypatch's undo did) falls back to TorchInductor's default."""
    import torch._inductor.config as inductor_config

    from torchrl_r2.regional_compile import check_cpu_compiler

    saved = inductor_config.get_config_copy()
    try:
        del inductor_config.cpp.cxx
        with pytest.raises(AttributeError):
            inductor_config.cpp.cxx
        check_cpu_compiler("regional", "cpu")  # g++ (or $CXX), as TorchInductor's default
    finally:
        inductor_config.load_config(saved)
    assert inductor_config.cpp.cxx == saved["cpp.cxx"]
    make_agent(R2DreamerConfig(size="tiny"), action_dim=1, compile_update="off")  # eager needs none


@pytest.mark.parametrize("compile_update", ["regional", "full"])
def test_a_compiled_agent_policy_pickles_without_its_cells(compile_update):
    """The async collector's process gets the policy by pickle: compiled code stays behind, eager runs there."""
    import pickle

    from tensordict import TensorDict

    agent, _ = _agent_and_sample(compile_update=compile_update)
    norms = [m for m in agent.policy.modules() if get_cell(m, "normalise") is not None]
    assert len(norms) == (4 if compile_update == "regional" else 0)  # the encoder's fused norms
    copy = pickle.loads(pickle.dumps(agent.policy))
    assert not [m for m in copy.modules() if get_cell(m, "normalise") is not None]
    nets = agent.nets
    frame = TensorDict(
        {
            "pixels": torch.randint(0, 256, (2, 3, 64, 64), dtype=torch.uint8),
            "state": torch.zeros(2, nets.state_dim),
            "belief": torch.zeros(2, nets.belief_dim),
            "previous_action": torch.zeros(2, nets.action_dim),
            "is_init": torch.ones(2, 1, dtype=torch.bool),
        },
        [2],
    )
    torch.manual_seed(3)
    expected = agent.policy(frame.clone())["action"]
    torch.manual_seed(3)
    torch.testing.assert_close(copy(frame.clone())["action"], expected)
