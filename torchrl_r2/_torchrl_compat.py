"""Every private name of TorchRL 0.14.1 (and tensordict) that this package uses, in this one file.

A TorchRL upgrade means reading this file and ``tests/test_torchrl_compat.py``, which
pins what it relies on: the names exist, with the signatures and behaviour used here.
No other module of the package reaches a private TorchRL name; they use the public
names below instead. Two kinds:

- **Names we call or read**: :func:`dreamer_v3_rms_norm`, the norm and block-linear
  classes TorchRL keeps private (:data:`TORCHRL_RMS_NORM`,
  :data:`TORCHRL_CHANNEL_RMS_NORM`, :data:`TORCHRL_BLOCK_LINEAR`) and
  :func:`parallel_env_workers`.
- **Private hooks we override**: TorchRL calls an underscore method that a subclass is
  meant to replace (``EnvBase._step``, ``Transform._apply_transform``,
  ``RSSMRolloutV3._loop``, ``DreamerV3OptimizationStepper._forward_backward``, ...).
  Each base class below overrides that hook once, to call a public method of ours, whose
  default is TorchRL's own code; our subclasses override the public method. The
  private steps those subclasses call (``RSSMPriorV3._belief_and_logits``,
  ``RSSMRolloutV3._step``, ...) are public methods here too.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.transforms import Transform
from torchrl.modules import RSSMPosteriorV3, RSSMPriorV3, RSSMRolloutV3
from torchrl.modules.models import model_based as _model_based
from torchrl.trainers.algorithms import DreamerV3OptimizationStepper

# No __all__: the names below are for this package's modules, not an API of their own.

#: TorchRL's RMSNorm of DreamerV3's MLPs and RSSM (``weight``, ``eps``), swapped for ours on load.
TORCHRL_RMS_NORM: type = _model_based._DreamerV3RMSNorm
#: TorchRL's channel RMSNorm of DreamerV3's CNNs (``weight``, ``eps``; over dim ``-3`` of ``(..., C, H, W)``).
TORCHRL_CHANNEL_RMS_NORM: type = _model_based._DreamerV3ChannelRMSNorm
#: TorchRL's block-diagonal linear layer of the block GRU (``weight [blocks, in, out]``, ``bias``, ``num_blocks``).
TORCHRL_BLOCK_LINEAR: type = _model_based._DreamerV3BlockLinear


def dreamer_v3_rms_norm(value: torch.Tensor, weight: torch.Tensor, eps: float) -> torch.Tensor:
    """TorchRL's DreamerV3 RMS norm: ``F.rms_norm`` of the last dim in float32, cast back to ``value``'s dtype.

    Examples:
        >>> import torch
        >>> dreamer_v3_rms_norm(torch.full((2, 4), 3.0), torch.full((4,), 2.0), 0.0)
        tensor([[2., 2., 2., 2.],
                [2., 2., 2., 2.]])
    """
    return _model_based._dreamer_v3_rms_norm(value, weight, eps)


def parallel_env_workers(env: EnvBase) -> list:
    """The worker processes of a :class:`~torchrl.envs.ParallelEnv` (its ``_workers``), ``[]`` for any other env.

    A :class:`~torchrl.envs.TransformedEnv` answers for its base env (TorchRL forwards
    unknown attributes to it).

    Examples:
        >>> from torchrl_r2.envs import make_env
        >>> parallel_env_workers(make_env("cartpole_balance", from_pixels=False))
        []
    """
    return list(getattr(env, "_workers", None) or [])


class EnvHooks(EnvBase):
    """:class:`~torchrl.envs.EnvBase` whose three private hooks call :meth:`reset_env`, :meth:`step_env`,
    :meth:`seed_env`.

    Subclasses implement the three public methods; TorchRL's ``reset``, ``step`` and
    ``set_seed`` reach them through ``_reset``, ``_step`` and ``_set_seed``.
    """

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        return self.reset_env(tensordict, **kwargs)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.step_env(tensordict)

    def _set_seed(self, seed: int | None) -> None:
        self.seed_env(seed)

    def reset_env(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        """The first step's output (TorchRL's ``EnvBase._reset``)."""
        raise NotImplementedError

    def step_env(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The next step's output for the action in ``tensordict`` (TorchRL's ``EnvBase._step``)."""
        raise NotImplementedError

    def seed_env(self, seed: int | None) -> None:
        """Seed the simulator (TorchRL's ``EnvBase._set_seed``)."""
        raise NotImplementedError


class TransformHooks(Transform):
    """:class:`~torchrl.envs.transforms.Transform` whose private per-entry hooks call :meth:`apply_to` and
    :meth:`invert`.

    Both default to TorchRL's own hooks (identity for the inverse).
    """

    def _apply_transform(self, value: torch.Tensor) -> torch.Tensor:
        return self.apply_to(value)

    def _inv_apply_transform(self, value: torch.Tensor) -> torch.Tensor:
        return self.invert(value)

    def apply_to(self, value: torch.Tensor) -> torch.Tensor:
        """One ``in_keys`` entry, transformed (TorchRL's ``Transform._apply_transform``)."""
        return Transform._apply_transform(self, value)

    def invert(self, value: torch.Tensor) -> torch.Tensor:
        """One ``in_keys_inv`` entry, inverse-transformed (TorchRL's ``Transform._inv_apply_transform``)."""
        return Transform._inv_apply_transform(self, value)


class RSSMPriorHooks(RSSMPriorV3):
    """:class:`~torchrl.modules.RSSMPriorV3` with its private steps under public names."""

    def _update_belief(self, state: torch.Tensor, belief: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.update_belief(state, belief, action)

    def update_belief(self, state: torch.Tensor, belief: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The next belief ``[..., D]`` (TorchRL's ``_update_belief``, which :meth:`belief_and_logits` calls)."""
        return RSSMPriorV3._update_belief(self, state, belief, action)

    def belief_and_logits(
        self, state: torch.Tensor, belief: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(prior_logits [..., S, K], belief [..., D])`` without sampling (TorchRL's ``_belief_and_logits``)."""
        return self._belief_and_logits(state, belief, action)


class RSSMPosteriorHooks(RSSMPosteriorV3):
    """:class:`~torchrl.modules.RSSMPosteriorV3` with its private logits step under a public name."""

    def raw_logits(self, belief: torch.Tensor, obs_embedding: torch.Tensor) -> torch.Tensor:
        """The posterior logits ``[..., S, K]`` of a belief and an embedding (TorchRL's ``_logits``)."""
        return self._logits(belief, obs_embedding)


class RSSMRolloutHooks(RSSMRolloutV3):
    """:class:`~torchrl.modules.RSSMRolloutV3` with its private hooks and steps under public names.

    TorchRL's ``forward`` runs ``_loop`` (or its scan, ``_scan``) on plain tensors when
    ``_check_fast_path`` held at construction; :meth:`takes_tensor_path`, :meth:`loop`
    and :meth:`scan` are those hooks, TorchRL's by default.
    """

    def _check_fast_path(self) -> bool:
        return self.takes_tensor_path()

    def _loop(self, state, belief, action, embedding, reset):
        return self.loop(state, belief, action, embedding, reset)

    def _scan(self, state, belief, action, embedding, reset, *, unroll: int = 1):
        return self.scan(state, belief, action, embedding, reset, unroll=unroll)

    def takes_tensor_path(self) -> bool:
        """Whether ``forward`` takes the tensor path (TorchRL's ``_check_fast_path``, asked once, in ``__init__``)."""
        return RSSMRolloutV3._check_fast_path(self)

    def loop(self, state, belief, action, embedding, reset) -> tuple[torch.Tensor, ...]:
        """The recurrence over ``T`` as a Python loop: TorchRL's seven outputs (TorchRL's ``_loop``)."""
        return RSSMRolloutV3._loop(self, state, belief, action, embedding, reset)

    def scan(self, state, belief, action, embedding, reset, *, unroll: int = 1) -> tuple[torch.Tensor, ...]:
        """The recurrence as one scan (TorchRL's ``_scan``, which ``compile_rollout("scan")`` selects)."""
        return RSSMRolloutV3._scan(self, state, belief, action, embedding, reset, unroll=unroll)

    def torchrl_step(self, state, belief, action_t, embedding_t, reset_t) -> tuple[torch.Tensor, ...]:
        """TorchRL's step (``_step``).

        Returns ``(masked state, masked belief, action, prior logits, belief, posterior logits)``.
        """
        return self._step(state, belief, action_t, embedding_t, reset_t)

    @property
    def compiled_step(self):
        """The step that ``compile_rollout("step")`` compiled (TorchRL's ``_step_fn``), or ``None``."""
        return self._step_fn

    @property
    def tensor_path(self) -> bool:
        """What :meth:`takes_tensor_path` answered at construction (TorchRL's ``_fast_path``)."""
        return self._fast_path


class OptimizationStepperHooks(DreamerV3OptimizationStepper):
    """:class:`~torchrl.trainers.algorithms.DreamerV3OptimizationStepper` whose compiled pass is
    :meth:`forward_backward`.

    TorchRL's ``step`` (and ``warmup``, which wraps it in ``torch.compile`` and
    ``CudaGraphModule``) runs the private ``_forward_backward``; it calls the public
    method, TorchRL's by default.
    """

    def _forward_backward(self, sample: TensorDictBase) -> TensorDictBase:
        return self.forward_backward(sample)

    def forward_backward(self, sample: TensorDictBase) -> TensorDictBase:
        """The losses of ``sample`` after their backward pass (TorchRL's ``_forward_backward``)."""
        return DreamerV3OptimizationStepper._forward_backward(self, sample)
