"""REINFORCE actor loss with a tensor imagination loop under ``no_grad``.

Why it replaces :class:`torchrl.objectives.DreamerV3ActorLoss` in our learner:
TorchRL imagines through ``DreamerEnv.rollout``, i.e. an env step per imagined
step (``step_mdp``, spec checks, TensorDict copies) with an autograd graph
recorded through the actor and the prior that REINFORCE never uses. At the
"tiny" size that plumbing is about 95% of the actor loss (0.36 s of TensorDict
work for 512 starts x 15 steps, against well under 0.05 s of maths). This class
keeps the keys, the outputs and the maths of TorchRL's loss (an equivalence
test checks the losses match for the same random stream) and changes how
the rollout runs: plain tensors, no graph, the reward, value and continuation
heads evaluated once on all ``H + 1`` imagined states. One default differs from
TorchRL's: the first imagined state's weight is ``gamma * c_0``, as in the
authors' code (``discount_first_step=False`` restores TorchRL's ``c_0``; with
TorchRL's script, which sets ``gamma=1`` and puts the discount into the continue
target, both are ``c_0``). It accepts what ``DreamerV3ActorLoss`` accepts (the
prior inside a ``TensorDictSequential``, as TorchRL's script builds it; no
continuation model) except ``use_reinforce=False``: with no graph through the
imagination there is no reparameterised gradient.
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import RSSMPriorV3
from torchrl.modules.distributions.utils import has_analytic_entropy, rsample_and_log_prob
from torchrl.objectives import DreamerV3ActorLoss

from torchrl_r2.cells import get_cell
from torchrl_r2.objectives.keys import AcceptedKeysMixin
from torchrl_r2.profiling import phase_scope
from torchrl_r2.validation import check_entries

__all__ = ["ImaginationActorLoss"]


def _align(source: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """Give a per-step log-prob or entropy ``(N, H)`` / ``(N, H, A)`` the shape ``(N, H, 1)``."""
    if source.ndim == reference.ndim - 1:
        return source.unsqueeze(-1)
    if source.ndim == reference.ndim + 1:
        return source.sum(-1, keepdim=True)
    return source


class ImaginationActorLoss(AcceptedKeysMixin, DreamerV3ActorLoss):
    """DreamerV3 REINFORCE actor loss (paper's ``L_actor``) with a fast imagination loop.

    A drop-in for ``DreamerV3ActorLoss(..., use_reinforce=True,
    continuation_model=...)``: same constructor, keys (:attr:`tensor_keys`), value
    estimator (``make_value_estimator``), return normaliser (``retnorm``) and
    outputs, so ``DreamerV3ValueLoss`` and ``DreamerV3Loss`` consume it unchanged.
    From ``N`` start states it samples ``H`` actions with the actor
    (``ExplorationType.RANDOM``) and steps the prior of the imagination env's
    transition module, all under ``torch.no_grad``; then

    ``loss_actor = -mean(w_k * (log pi(a_k | s_k) * sg(A_k) / max(1, S) + eta * H[pi(. | s_k)]))``

    with ``A_k = R^lambda_k - v(s_k)``, ``S`` the EMA 5-95% return range and ``w``
    the weights ``w_k = prod_{j<=k} gamma * c_j`` of the imagined states
    ``k = 0 .. H-1`` (``c_j`` the continuation probability of state ``j``), as the
    authors' code; with ``discount_first_step=False`` the first factor is ``c_0``
    (TorchRL's ``DreamerV3ActorLoss``). The weights are written as
    ``discount_weight``, which ``DreamerV3ValueLoss`` reads for the critic loss.
    Only the actor receives gradients.

    Args:
        actor_model, value_model, model_based_env: as in ``DreamerV3ActorLoss``.
            ``model_based_env.world_model`` must be a ``WorldModelWrapper`` whose
            transition module maps ``(state, belief, action)`` to ``(logits, state,
            belief)`` (TorchRL's ``RSSMPriorV3`` wiring: a ``TensorDictModule`` with
            ``in_keys=[state, belief, action]`` and ``out_keys=[_, state, belief]``,
            alone or in a ``TensorDictSequential`` / ``SafeSequential``) and whose
            reward module writes the decoded ``reward``.

    Keyword Args:
        continuation_model (TensorDictModuleBase, optional): Writes the
            ``continuation`` probability of a state. ``None``: every continuation is
            ``1`` and the returns are TorchRL's TD(lambda) estimate, as in TorchRL.
            Defaults to ``None``.
        use_reinforce (bool, optional): Must be ``True`` (the imagination runs
            without a graph, so there is no reparameterised gradient). Defaults to
            ``True``.
        discount_first_step (bool, optional): Include ``gamma`` in the first
            weight, ``w_0 = gamma * c_0`` (the authors' code); ``False`` gives
            ``w_0 = c_0`` (TorchRL's). Used when ``discount_loss``. Defaults to ``True``.
        **kwargs: The other keyword arguments of ``DreamerV3ActorLoss``
            (``imagination_horizon``, ``entropy_bonus``, ``return_normalization*``,
            ``discount_loss``).

    Reads ``state`` ``[N, S*K]`` and ``belief`` ``[N, D]``; returns ``(losses,
    imagined)`` where ``imagined`` is ``[N, H]`` with ``state``, ``belief``,
    ``action``, ``continuation``, ``lambda_target``, ``discount_weight`` and, under
    ``"next"``, ``state``, ``belief``, ``reward``, ``continuation``.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_agent
        >>> agent = make_agent(R2DreamerConfig(size="tiny", imagination_horizon=3), action_dim=2)
        >>> type(agent.loss_module.actor_loss).__name__
        'ImaginationActorLoss'
    """

    def __init__(
        self,
        actor_model,
        value_model,
        model_based_env,
        *,
        use_reinforce: bool = True,
        discount_first_step: bool = True,
        **kwargs,
    ):
        if not use_reinforce:
            raise ValueError(
                "ImaginationActorLoss supports use_reinforce=True only (imagination runs "
                "under no_grad); use torchrl.objectives.DreamerV3ActorLoss for the "
                "reparameterised estimator."
            )
        if not isinstance(discount_first_step, bool):
            raise TypeError(f"discount_first_step must be a bool, got {discount_first_step!r}.")
        super().__init__(actor_model, value_model, model_based_env, use_reinforce=True, **kwargs)
        self.discount_first_step = discount_first_step
        world_model = model_based_env.world_model
        transition = world_model.get_transition_model_operator()
        # TorchRL's script (and its docs) wrap the prior's module in a one-module sequence.
        while isinstance(transition, TensorDictSequential) and len(transition.module) == 1:
            transition = transition.module[0]
        keys = self.tensor_keys
        expected = [keys.state, keys.belief, keys.action]
        if (
            not isinstance(transition, TensorDictModule)
            or list(transition.in_keys) != expected
            or list(transition.out_keys[1:]) != expected[:2]
        ):
            raise ValueError(
                "ImaginationActorLoss needs the imagination env's transition module to be a "
                f"TensorDictModule (alone or in a one-module TensorDictSequential) reading {expected} "
                f"and writing [_, {keys.state!r}, {keys.belief!r}]; got {type(transition).__name__} with "
                f"in_keys {list(getattr(transition, 'in_keys', []))} and out_keys "
                f"{list(getattr(transition, 'out_keys', []))}."
            )
        self.__dict__["_transition"] = transition.module
        self.__dict__["_reward_model"] = world_model.get_reward_operator()

    def imagine_step(
        self, state: torch.Tensor, belief: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One imagined step: the actor's sampled action, then the prior's next state and belief.

        The per-step cell that regional compilation compiles, under ``no_grad``
        (:func:`~torchrl_r2.compile_cells.compile_cells`: one graph for all ``H``
        steps). It samples with the exploration type in force (:meth:`_imagine` sets
        ``RANDOM``).

        Args:
            state (torch.Tensor): ``[N, S*K]``.
            belief (torch.Tensor): ``[N, D]``.

        Returns:
            ``(action [N, A], next_state [N, S*K], next_belief [N, D])``.

        Examples:
            >>> import torch
            >>> from torchrl_r2 import R2DreamerConfig, make_agent
            >>> agent = make_agent(R2DreamerConfig(size="tiny"), action_dim=2)
            >>> loss, nets = agent.loss_module.actor_loss, agent.nets
            >>> action, state, belief = loss.imagine_step(torch.zeros(3, nets.state_dim), torch.zeros(3, nets.belief_dim))
            >>> action.shape, state.shape == (3, nets.state_dim)
            (torch.Size([3, 2]), True)
        """
        keys = self.tensor_keys
        step = TensorDict({keys.state: state, keys.belief: belief}, batch_size=state.shape[:-1])
        action = self.actor_model(step).get(keys.action)
        _, state, belief = self.__dict__["_transition"](state, belief, action)
        return action, state, belief

    @torch.no_grad()
    def _imagine(self, state: torch.Tensor, belief: torch.Tensor) -> tuple[TensorDictBase, torch.Tensor]:
        keys, horizon = self.tensor_keys, self.imagination_horizon
        states, beliefs, actions = [state], [belief], []
        # The compiled cell (regional compilation) or the eager step: one graph for every imagined step.
        step = get_cell(self, "imagine_step") or self.imagine_step
        with set_exploration_type(ExplorationType.RANDOM):
            for _ in range(horizon):
                action, state, belief = step(state, belief)
                states.append(state)
                beliefs.append(belief)
                actions.append(action)
        # (N, H+1, S*K), (N, H+1, D): start state plus H imagined states
        imagined = TensorDict(
            {keys.state: torch.stack(states, -2), keys.belief: torch.stack(beliefs, -2)},
            batch_size=(*state.shape[:-1], horizon + 1),
        )
        self._reward_model(imagined)
        self.__dict__["value_model"](imagined)
        if self.__dict__["continuation_model"] is not None:
            self.__dict__["continuation_model"](imagined)
        # (N, H, A)
        return imagined, torch.stack(actions, -2)

    def forward(self, tensordict: TensorDictBase) -> tuple[TensorDictBase, TensorDictBase]:
        keys = self.tensor_keys
        expected = {keys.state: (None, "float"), keys.belief: (None, "float")}
        transition = self.__dict__["_transition"]
        if isinstance(transition, RSSMPriorV3):
            size = transition.num_categoricals * transition.num_classes
            expected = {keys.state: ([(size,)], "float"), keys.belief: ([(transition.rnn_hidden_dim,)], "float")}
        check_entries(tensordict, expected, owner=type(self).__name__)
        with phase_scope("imagination"):
            imagined, actions = self._imagine(
                tensordict.get(keys.state).detach(), tensordict.get(keys.belief).detach()
            )
        # (N, H+1, 1) heads of every imagined state
        reward = imagined.get(keys.reward)
        value = imagined.get(keys.value)
        modelled = self.__dict__["continuation_model"] is not None
        # (N, H+1, 1); without a continuation model every imagined state continues
        continuation = imagined.get(keys.continuation) if modelled else torch.ones_like(reward)
        # (N, H, 1): returns from the rewards, values and continuations of s_1..s_H
        # (TorchRL's TD(lambda) estimator without a continuation model)
        lambda_target = self.lambda_target(
            reward[..., 1:, :], value[..., 1:, :], continuation[..., 1:, :] if modelled else None
        )
        if self.discount_loss:
            gamma = self.value_estimator.gamma.to(lambda_target)
            # (N, H, 1): w_k = prod_{j<=k} gamma * c_j (w_0 = c_0 without discount_first_step)
            root = continuation[..., :-1, :]
            first = gamma * root[..., :1, :] if self.discount_first_step else root[..., :1, :]
            discount = torch.cat([first, gamma * root[..., 1:, :]], -2).cumprod(-2)
        else:
            discount = torch.ones_like(lambda_target)

        horizon = self.imagination_horizon
        fake_data = TensorDict(
            {
                keys.state: imagined.get(keys.state)[..., :-1, :],
                keys.belief: imagined.get(keys.belief)[..., :-1, :],
                keys.action: actions,
                keys.continuation: continuation[..., :-1, :],
                "lambda_target": lambda_target,
                keys.discount_weight: discount,
                "next": {
                    keys.state: imagined.get(keys.state)[..., 1:, :],
                    keys.belief: imagined.get(keys.belief)[..., 1:, :],
                    keys.reward: reward[..., 1:, :],
                    keys.continuation: continuation[..., 1:, :],
                },
            },
            batch_size=(*imagined.batch_size[:-1], horizon),
        )
        if not modelled:  # as TorchRL's: no continuation entries
            fake_data = fake_data.exclude(keys.continuation, ("next", keys.continuation))

        # The only graph: log-probability and entropy of the stopped actions and states.
        policy = self.actor_model.get_dist(fake_data.select(*self.actor_model.in_keys, strict=False))
        log_prob = _align(policy.log_prob(fake_data.get(keys.action)), lambda_target)
        return_scale = self._return_scale(lambda_target)
        advantage = (lambda_target - value[..., :-1, :]) / return_scale
        actor_loss = -(discount * log_prob * advantage).mean()
        if self.entropy_bonus > 0:
            if has_analytic_entropy(policy):
                entropy = policy.entropy()
            else:
                entropy = -rsample_and_log_prob(policy)[1]
            entropy = (discount * _align(entropy, discount)).mean()
            actor_loss = actor_loss - self.entropy_bonus * entropy
        else:
            entropy = actor_loss.new_zeros(())
        losses = TensorDict(
            {
                "loss_actor": actor_loss,
                "actor_entropy": entropy.detach(),
                "return_low": self.return_low.detach().clone(),
                "return_high": self.return_high.detach().clone(),
                "return_scale": return_scale.detach().clone(),
                "continuation_mean": continuation[..., 1:, :].mean(),
            }
        )
        return losses, fake_data
