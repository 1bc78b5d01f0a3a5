"""Assemble the whole learner from TorchRL's DreamerV3 classes and ours.

:func:`make_agent` returns an :class:`R2DreamerAgent`: the networks
(:class:`~torchrl_r2.DreamerNets`), the world model, the learner's loss
(:class:`~torchrl_r2.learner_loss.R2DreamerLoss`, whose model loss the method's registry
entry builds, :mod:`torchrl_r2.methods`), the optimiser ``config.optimizer`` names
(LaProp + AGC by default), the slow-critic updater (plus the model loss's own
per-update step, DreamerPro's EMA target), the update stepper, the acting policy and
the imagination env. Every setting is passed explicitly with the paper's value:
TorchRL's DreamerV3 defaults differ; every loss weight comes from the config's one
table (:meth:`~torchrl_r2.R2DreamerConfig.loss_weight_table`). One update reads in
two files: :mod:`torchrl_r2.learner_loss` (the loss) and :mod:`torchrl_r2.stepper`
(the step).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.data import TensorSpec
from torchrl.envs.model_based import DreamerEnv
from torchrl.objectives import DreamerV3ValueLoss, LossModule, SoftUpdate
from torchrl.objectives.utils import TargetNetUpdater, ValueEstimators
from torchrl.trainers.algorithms import DreamerV3Optimizer

from torchrl_r2.cells import resolve_compile_mode
from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.learner_loss import R2DreamerLoss
from torchrl_r2.nets import DreamerNets
from torchrl_r2.objectives.imagination import ImaginationActorLoss
from torchrl_r2.optim import LaProp
from torchrl_r2.precision import resolve_mixed_precision
from torchrl_r2.regional_compile import check_cpu_compiler, compile_cells
from torchrl_r2.stepper import R2DreamerStepper, TargetUpdaters, UpdateGuard
from torchrl_r2.validation import check_entries

__all__ = [
    "R2DreamerAgent",
    "check_replay_batch",
    "make_agent",
    "make_learner_loss",
    "make_model_loss",
    "OPTIMIZER_CLASSES",
]


#: ``config.optimizer`` name -> optimiser class; both take the same keywords.
OPTIMIZER_CLASSES: dict[str, type[torch.optim.Optimizer]] = {
    "laprop": LaProp,
    "torchrl": DreamerV3Optimizer,
}


def make_model_loss(config: R2DreamerConfig, nets: DreamerNets) -> LossModule:
    """Return the world-model loss of ``nets.method`` (the method ``config.method`` names), over ``nets``.

    Args:
        config (R2DreamerConfig): The method's settings (``config.method``) and the
            shared weights (``config.world_model_weights``).
        nets (DreamerNets): Networks built for the same config.

    The builder of the method's registry entry makes the loss from the method's
    settings and the shared weights; its ``pixels`` key is then set to the
    observation key of ``nets``.

    Returns:
        A loss with TorchRL's ``DreamerV3ModelLoss`` interface (``forward(sample) ->
        (losses, posterior)``).

    Examples:
        >>> from torchrl_r2 import DreamerNets, R2DreamerConfig, make_model_loss
        >>> cfg = R2DreamerConfig(size="tiny", method="dreamer")
        >>> type(make_model_loss(cfg, DreamerNets(cfg, action_dim=2))).__name__
        'ReconstructionWorldModelLoss'
    """
    loss = nets.method.build_loss(nets.world_model(), nets, config.method, config.world_model_weights)
    loss.set_keys(pixels=nets.observation_key)
    return loss


@dataclass
class R2DreamerAgent:
    """Everything needed to train and act; built by :func:`make_agent`.

    Attributes:
        config (R2DreamerConfig): The configuration it was built from.
        nets (DreamerNets): All trainable networks (one owner of the parameters).
        loss_module (R2DreamerLoss): World-model + actor (:class:`ImaginationActorLoss`)
            + critic + replay-critic loss (TorchRL's ``DreamerV3Loss``, each term
            weighted by the config's loss-weight table).
        optimizer (torch.optim.Optimizer): One optimiser over all parameters, the
            class :data:`OPTIMIZER_CLASSES` maps ``config.optimizer`` to
            (:class:`~torchrl_r2.optim.LaProp` with AGC and warm-up, or TorchRL's
            ``DreamerV3Optimizer``).
        target_updater (SoftUpdate): Slow-critic EMA (``tau = slow_critic_tau``).
        stepper (R2DreamerStepper): TorchRL's ``DreamerV3OptimizationStepper`` (one
            forward/backward/step per update) with bf16 autocast available on CPU too.
            After the optimiser step it runs ``target_updater``, chained with
            ``model_updater`` in a :class:`~torchrl_r2.stepper.TargetUpdaters` when
            there is one.
        policy (TensorDictSequential): Recurrent acting policy for collectors.
        imagination_env (DreamerEnv): The latent imagination environment.
        model_updater (TargetNetUpdater or None): The model loss's own per-update
            step (its method's ``build_updater``: DreamerPro's EMA target,
            prototype norm and update count), ``None`` for the other losses.
    """

    config: R2DreamerConfig
    nets: DreamerNets
    loss_module: R2DreamerLoss
    optimizer: torch.optim.Optimizer
    target_updater: SoftUpdate
    stepper: R2DreamerStepper
    policy: TensorDictSequential
    imagination_env: DreamerEnv
    model_updater: TargetNetUpdater | None = None

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        """Run one learner update on a ``[B, T]`` replay batch.

        The batch is checked first (metadata only): ``state`` ``[B, T, S*K]``,
        ``belief`` ``[B, T, D]``, ``action`` ``[B, T, A]`` in the parameters' dtype
        (one-hot rows for discrete actions, :attr:`DreamerNets.action_space`),
        ``is_init`` bool ``[B, T, 1]``, and under ``"next"`` the observation (uint8
        ``[B, T, C, H, W]`` pixels or float ``[B, T, O]``), float ``reward`` and bool
        ``done`` / ``terminated`` ``[B, T, 1]``, all on the parameters' device, with
        ``T >= 2``. A wrong entry raises one error naming it, the expected and the
        actual shape, dtype or device. Row ``t`` steps from ``state``, ``belief`` and
        ``action`` into the ``"next"`` frame; ``is_init`` marks the rows whose inputs
        the RSSM zeroes (:func:`~torchrl_r2.training.frames.learner_batch` builds such
        batches from replay, with ``is_init`` on the steps into an episode's first frame).

        Returns the detached scalar metrics (every ``loss_*`` term and the
        diagnostics); writes the detached posterior under ``"replay_context"`` of
        ``batch``.
        """
        check_replay_batch(batch, self.nets)
        return self.stepper.step(None, batch)

    def state_dict(self) -> dict:
        """Networks, slow critic, return-normaliser and optimiser state."""
        return {"loss_module": self.loss_module.state_dict(), "stepper": self.stepper.state_dict()}

    def load_state_dict(self, state_dict: dict) -> None:
        """Restore :meth:`state_dict` output."""
        self.loss_module.load_state_dict(state_dict["loss_module"])
        self.stepper.load_state_dict(state_dict["stepper"])


def check_replay_batch(batch: TensorDictBase, nets: DreamerNets) -> None:
    """Check a learner batch against the networks' sizes; see :meth:`R2DreamerAgent.update`.

    Examples:
        >>> from torchrl_r2 import DreamerNets, R2DreamerConfig, make_sample
        >>> cfg = R2DreamerConfig(size="tiny")
        >>> check_replay_batch(make_sample(cfg, action_dim=3, batch=2, length=1), DreamerNets(cfg, 3))
        Traceback (most recent call last):
        ...
        ValueError: R2DreamerAgent.update needs a [B, T] batch with T >= 2; got batch_size [2, 1].
    """
    owner = "R2DreamerAgent.update"
    if not isinstance(batch, TensorDictBase):
        raise TypeError(f"{owner} takes a TensorDict [B, T]; got {type(batch).__name__}.")
    if batch.batch_dims != 2 or batch.batch_size[0] < 1 or batch.batch_size[1] < 2:
        raise ValueError(f"{owner} needs a [B, T] batch with T >= 2; got batch_size {list(batch.batch_size)}.")
    parameter = next(nets.parameters())
    flag = ([(1,), ()], torch.bool)
    observation = ([nets.observation_shape], torch.uint8) if nets.from_pixels else ([nets.observation_shape], "float")
    expected = {
        "state": ([(nets.state_dim,)], parameter.dtype),
        "belief": ([(nets.belief_dim,)], parameter.dtype),
        "action": ([(nets.action_dim,)], parameter.dtype),
        "is_init": flag,
        ("next", nets.observation_key): observation,
        ("next", "reward"): ([(1,), ()], "float"),
        ("next", "done"): flag,
        ("next", "terminated"): flag,
    }
    check_entries(batch, expected, owner=owner, device=parameter.device)


def make_agent(
    config: R2DreamerConfig,
    action_dim: int | None = None,
    observation_shape: tuple[int, ...] = (3, 64, 64),
    *,
    action_spec: TensorSpec | None = None,
    device: torch.device | str = "cpu",
    compile_update: bool | str = False,
    cudagraph: bool = False,
    mixed_precision: bool | str = False,
    guard: UpdateGuard | None = None,
) -> R2DreamerAgent:
    """Build the learner for an environment with these action and observation shapes.

    Args:
        config (R2DreamerConfig): Hyperparameters (paper defaults).
        action_dim (int, optional): Continuous action size ``A`` (actions in ``[-1, 1]``).
        observation_shape (tuple[int, ...], optional): ``(C, H, W)`` uint8 pixels
            or ``(O,)`` vectors. Defaults to ``(3, 64, 64)``.

    Keyword Args:
        action_spec (TensorSpec, optional): The env's action spec, in place of
            ``action_dim``; it picks the actor head (:class:`~torchrl_r2.modules.ActionSpace`):
            ``Bounded`` (float) the continuous bounded-normal actor, ``OneHot`` /
            ``Categorical`` the one-hot actor (1% unimix, Gumbel straight-through
            samples), ``MultiOneHot`` / ``MultiCategorical`` its multi-discrete form.
            Any other spec raises ``TypeError`` naming it. Give exactly one of
            ``action_dim`` and ``action_spec``.
        device (torch.device or str, optional): Where the parameters live.
            Defaults to ``"cpu"``.
        compile_update (bool or str, optional): One of
            :data:`~torchrl_r2.cells.COMPILE_MODES`. ``"off"`` (or ``False``):
            eager. ``"regional"``: ``torch.compile`` of the per-step cells, the RSSM
            posterior step and the imagination step, each compiled on its first call
            and reused for every step (:mod:`torchrl_r2.regional_compile`). ``"full"``
            (or ``True``): the whole forward/backward of the update (call
            ``agent.stepper.warmup(batch)`` first). Defaults to ``False``.
        cudagraph (bool, optional): Capture in CUDA graphs (CUDA only): with
            ``compile_update="regional"`` each cell (``torch.compile(mode="reduce-overhead")``),
            otherwise the whole forward/backward (call ``agent.stepper.warmup(batch)``
            first). Defaults to ``False``.
        mixed_precision (bool or str, optional): bfloat16 autocast of the forward pass, on
            CPU and CUDA (:class:`~torchrl_r2.stepper.R2DreamerStepper`; TorchRL's
            stepper applies it on CUDA only). ``"auto"``: only where ``device`` computes
            bf16 natively (:func:`~torchrl_r2.precision.resolve_mixed_precision`, the run
            configs' default; bf16 is emulated elsewhere, 24-35x slower per matmul).
            Defaults to ``False`` (float32: the same maths on every machine).
        guard (NonFiniteGuard, optional): Skip updates whose batch, losses or
            gradient norm are not finite, before the optimiser step
            (:class:`~torchrl_r2.training.guard.NonFiniteGuard`; the Trainer always
            passes one). Defaults to ``None``.

    Returns:
        An :class:`R2DreamerAgent`.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_agent, make_sample
        >>> cfg = R2DreamerConfig(size="tiny", imagination_horizon=3)
        >>> agent = make_agent(cfg, action_dim=2)
        >>> metrics = agent.update(make_sample(cfg, action_dim=2, batch=2, length=4))
        >>> sorted(k for k in metrics.keys() if k.startswith("loss_"))[:3]
        ['loss_actor', 'loss_model_barlow', 'loss_model_continue']
        >>> from torchrl.data import OneHot  # discrete actions: the one-hot actor
        >>> agent = make_agent(cfg, action_spec=OneHot(4))
        >>> metrics = agent.update(make_sample(cfg, action_spec=OneHot(4), batch=2, length=4))
        >>> float(metrics["actor_entropy"]) > 0
        True
    """
    compile_mode = resolve_compile_mode(compile_update, "compile_update")
    if isinstance(mixed_precision, str):  # "auto" (a bool is taken as given; the run config warns for it)
        mixed_precision = resolve_mixed_precision(mixed_precision, device).mixed_precision
    check_cpu_compiler(compile_mode, device)
    nets = DreamerNets(config, action_dim, observation_shape, action_spec=action_spec).to(device)
    imagination_env = nets.imagination_env()
    loss_module = make_learner_loss(config, nets, imagination_env).to(device)
    target_updater = SoftUpdate(loss_module.value_loss, tau=config.slow_critic_tau)
    # Built after ``.to(device)``, like the slow critic's: updaters keep references to the tensors.
    method = nets.method
    model_updater = method.build_updater(loss_module.model_loss, config.method) if method.build_updater else None
    optimizer = OPTIMIZER_CLASSES[config.optimizer](
        loss_module.parameters(),
        lr=config.lr,
        agc=config.agc,
        beta1=config.beta1,
        beta2=config.beta2,
        eps=config.adam_eps,
        warmup_steps=config.warmup_updates,
    )
    stepper = R2DreamerStepper(
        loss_module,
        optimizer,
        target_updater if model_updater is None else TargetUpdaters(target_updater, model_updater),
        compile_train_step=compile_mode == "full",
        cudagraph=cudagraph and compile_mode != "regional",
        mixed_precision=mixed_precision,
        guard=guard,
        parameter_names=nets,
    )
    if compile_mode == "regional":
        compile_cells(loss_module, **({"mode": "reduce-overhead"} if cudagraph else {}))
    return R2DreamerAgent(
        config,
        nets,
        loss_module,
        optimizer,
        target_updater,
        stepper,
        nets.acting_policy(),
        imagination_env,
        model_updater,
    )


def make_learner_loss(config: R2DreamerConfig, nets: DreamerNets, imagination_env: DreamerEnv) -> R2DreamerLoss:
    """The learner's loss over ``nets``: the method's model loss, the actor in ``imagination_env``, the critic.

    Every setting is passed with the config's value (TorchRL's defaults differ), every
    weight from its loss-weight table.

    Examples:
        >>> from torchrl_r2 import DreamerNets, R2DreamerConfig
        >>> cfg = R2DreamerConfig(size="tiny")
        >>> nets = DreamerNets(cfg, action_dim=1)
        >>> make_learner_loss(cfg, nets, nets.imagination_env()).weights["loss_replay_value"]
        0.3
    """
    value_model = nets.value_model()
    # TorchRL's DreamerV3ActorLoss maths with a tensor imagination loop (see its docstring).
    actor_loss = ImaginationActorLoss(
        nets.actor,
        value_model,
        imagination_env,
        continuation_model=nets.continuation_model(),
        imagination_horizon=config.imagination_horizon,
        discount_loss=True,
        discount_first_step=config.discount_first_step,
        entropy_bonus=config.actor_entropy,
        use_reinforce=True,
        return_normalization=True,
        return_normalization_rate=config.return_norm_rate,
        return_normalization_quantiles=(0.05, 0.95),
        return_normalization_min_scale=1.0,
    )
    actor_loss.make_value_estimator(ValueEstimators.TDLambda, gamma=config.gamma, lmbda=config.lmbda)
    value_loss = DreamerV3ValueLoss(
        value_model,
        value_loss="two_hot",
        discount_loss=True,
        actor_loss=actor_loss,
        slow_critic_regularization=config.slow_critic_regularization,
    )
    return R2DreamerLoss(
        make_model_loss(config, nets),
        actor_loss,
        value_loss,
        weights=config.loss_weight_table(),
        continuation_horizon=config.discount_horizon,
        lmbda=config.lmbda,
    )
