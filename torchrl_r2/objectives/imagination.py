"""DreamerV3 actor loss with a tensor imagination loop: REINFORCE (the authors') or TorchRL's pathwise gradient.

Why it replaces :class:`torchrl.objectives.DreamerV3ActorLoss` in our learner:
TorchRL imagines through ``DreamerEnv.rollout``, i.e. an env step per imagined
step (``step_mdp``, spec checks, TensorDict copies) with an autograd graph
recorded through the actor and the prior that REINFORCE never uses. At the
"tiny" size that plumbing is about 95% of the actor loss (0.36 s of TensorDict
work for 512 starts x 15 steps, against well under 0.05 s of maths). This class
keeps the keys, the outputs and the maths of TorchRL's loss (equivalence tests
check that the losses, their gradients and the imagined data match for the same
random stream) and changes how the rollout runs: plain tensors, the reward, value
and continuation heads evaluated once on all ``H + 1`` imagined states, and, for
REINFORCE, no graph. Two defaults differ from TorchRL's, both the authors':
``use_reinforce=True`` (TorchRL's default is the pathwise gradient through the
imagined rollout, ``use_reinforce=False``, which this class also computes, with
the graph through imagination), and the first imagined state's weight
``gamma * c_0`` (``discount_first_step=False`` restores TorchRL's ``c_0``; with
TorchRL's script, which sets ``gamma=1`` and puts the discount into the continue
target, both are ``c_0``). :meth:`ImaginationActorLoss.with_torchrl_defaults`
gives both of TorchRL's. It accepts the imagination envs ``DreamerV3ActorLoss``
accepts whose transition is the prior as a ``TensorDictModule`` (alone or in a
one-module sequence, as TorchRL's script and tests build it).
"""

from __future__ import annotations

from contextlib import ExitStack
from typing import ClassVar

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import RSSMPriorV3
from torchrl.modules.distributions.utils import has_analytic_entropy, rsample_and_log_prob
from torchrl.objectives import DreamerV3ActorLoss
from torchrl.objectives.utils import hold_out_net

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
    """DreamerV3 actor loss (paper's ``L_actor``) with a fast imagination loop: REINFORCE or pathwise.

    A drop-in for ``DreamerV3ActorLoss``: same constructor, keys (:attr:`tensor_keys`),
    value estimator (``make_value_estimator``), return normaliser (``retnorm``) and
    outputs, so ``DreamerV3ValueLoss`` and ``DreamerV3Loss`` consume it unchanged.
    From ``N`` start states it samples ``H`` actions with the actor
    (``ExplorationType.RANDOM``) and steps the prior of the imagination env's
    transition module. Which gradient trains the actor:

    - ``use_reinforce=True`` (the default, the authors' choice): REINFORCE. The
      imagination runs under ``torch.no_grad`` and

      ``loss_actor = -mean(w_k * (log pi(a_k | s_k) * sg(A_k) / max(1, S) + eta * H[pi(. | s_k)]))``

      with ``A_k = R^lambda_k - v(s_k)``.
    - ``use_reinforce=False`` (TorchRL's default): the pathwise gradient. The
      imagination keeps its graph (the actor's reparameterised sample, the prior,
      the reward, value and continuation heads, whose parameters are held out, as
      in TorchRL) and ``loss_actor = -mean(w_k * R^lambda_k / max(1, S)) - eta *
      mean(w_k * H[pi(. | s_k)])``. It needs an actor whose samples carry a
      gradient (``rsample``).

    ``S`` is the EMA 5-95% return range and ``w`` the weights
    ``w_k = prod_{j<=k} gamma * c_j`` of the imagined states ``k = 0 .. H-1`` (``c_j``
    the continuation probability of state ``j``), as the authors' code; with
    ``discount_first_step=False`` the first factor is ``c_0`` (TorchRL's). The
    weights are written, detached, as ``discount_weight``, which
    ``DreamerV3ValueLoss`` reads for the critic loss. Only the actor receives
    gradients.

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
        use_reinforce (bool, optional): REINFORCE (``True``) or the pathwise gradient
            through the imagined rollout (``False``, TorchRL's default). Defaults to
            ``True``.
        discount_first_step (bool, optional): Include ``gamma`` in the first
            weight, ``w_0 = gamma * c_0`` (the authors' code); ``False`` gives
            ``w_0 = c_0`` (TorchRL's). Used when ``discount_loss``. Defaults to ``True``.
        **kwargs: The other keyword arguments of ``DreamerV3ActorLoss``
            (``imagination_horizon``, ``entropy_bonus``, ``return_normalization*``,
            ``discount_loss``).

    Reads ``state`` ``[N, S*K]`` and ``belief`` ``[N, D]``; returns ``(losses,
    imagined)``, as TorchRL's, where ``imagined`` is ``[N, H]`` and detached: ``state``,
    ``belief``, ``action``, what the actor writes beside it (``loc``, ``scale``, its
    log-probability when it returns one, ...), ``done`` and ``terminated`` (false:
    imagination does not end), ``lambda_target``, ``discount_weight``,
    ``continuation`` (with a continuation model) and, under ``"next"``, ``state``,
    ``belief``, ``reward``, ``done``, ``terminated`` and ``continuation``.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_agent
        >>> agent = make_agent(R2DreamerConfig(size="tiny", imagination_horizon=3), action_dim=2)
        >>> actor_loss = agent.loss_module.actor_loss
        >>> type(actor_loss).__name__, actor_loss.use_reinforce
        ('ImaginationActorLoss', True)
    """

    #: TorchRL 0.14.1's ``DreamerV3ActorLoss`` defaults where ours (the authors') differ.
    TORCHRL_DEFAULTS: ClassVar[dict] = {"use_reinforce": False, "discount_first_step": False}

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
        for name, flag in (("use_reinforce", use_reinforce), ("discount_first_step", discount_first_step)):
            if not isinstance(flag, bool):
                raise TypeError(f"{name} must be a bool, got {flag!r}.")
        super().__init__(actor_model, value_model, model_based_env, use_reinforce=use_reinforce, **kwargs)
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

    @classmethod
    def with_torchrl_defaults(cls, actor_model, value_model, model_based_env, **kwargs):
        """This loss with TorchRL 0.14.1's ``DreamerV3ActorLoss`` defaults (:attr:`TORCHRL_DEFAULTS`).

        The pathwise gradient (``use_reinforce=False``) and the first weight ``c_0``
        (``discount_first_step=False``): pass what a TorchRL script passes to
        ``DreamerV3ActorLoss`` and get TorchRL's loss and imagined data for the same
        random stream. Arguments given win over these defaults.

        Examples:
            >>> from torchrl_r2 import DreamerNets, R2DreamerConfig
            >>> nets = DreamerNets(R2DreamerConfig(size="tiny"), action_dim=2)
            >>> env = nets.imagination_env()
            >>> loss = ImaginationActorLoss.with_torchrl_defaults(nets.actor, nets.value_model(), env)
            >>> loss.use_reinforce, loss.discount_first_step
            (False, False)
        """
        defaults = {name: value for name, value in cls.TORCHRL_DEFAULTS.items() if name not in kwargs}
        return cls(actor_model, value_model, model_based_env, **defaults, **kwargs)

    def imagine_step(
        self, state: torch.Tensor, belief: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One imagined step: the actor's sampled action, then the prior's next state and belief.

        The per-step cell that regional compilation compiles, under ``no_grad``
        (:func:`~torchrl_r2.regional_compile.compile_cells`: one graph for all ``H``
        steps), for REINFORCE; the pathwise gradient runs it eagerly, with its graph.
        It samples with the exploration type in force (:meth:`_imagine` sets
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
            >>> action, state, belief = loss.imagine_step(torch.zeros(3, nets.state_dim),
            ...                                           torch.zeros(3, nets.belief_dim))
            >>> action.shape, state.shape == (3, nets.state_dim)
            (torch.Size([3, 2]), True)
        """
        keys = self.tensor_keys
        step = TensorDict({keys.state: state, keys.belief: belief}, batch_size=state.shape[:-1])
        action = self.actor_model(step).get(keys.action)
        _, state, belief = self.__dict__["_transition"](state, belief, action)
        return action, state, belief

    def _rollout(self, state: torch.Tensor, belief: torch.Tensor, step) -> tuple[TensorDictBase, torch.Tensor]:
        """``H`` steps of ``step`` from ``(state, belief)``, then the heads on all ``H + 1`` states."""
        keys, horizon = self.tensor_keys, self.imagination_horizon
        states, beliefs, actions = [state], [belief], []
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

    def _imagine(self, state: torch.Tensor, belief: torch.Tensor) -> tuple[TensorDictBase, torch.Tensor]:
        """The imagined states with their heads ``[N, H+1]`` and the actions ``[N, H, A]``.

        REINFORCE: under ``no_grad``, with the compiled cell when there is one. Pathwise:
        with the graph, the world model's, critic's and continuation model's parameters
        held out (TorchRL's ``hold_out_net``), so that only the actor is trained.
        """
        if self.use_reinforce:
            with torch.no_grad():
                # The compiled cell (regional compilation) or the eager step: one graph for every imagined step.
                return self._rollout(state, belief, get_cell(self, "imagine_step") or self.imagine_step)
        held = [self.model_based_env, self.__dict__["value_model"], self.__dict__["continuation_model"]]
        with ExitStack() as stack:
            for module in filter(None, held):
                stack.enter_context(hold_out_net(module))
            imagined, actions = self._rollout(state, belief, self.imagine_step)
        if torch.is_grad_enabled() and not actions.requires_grad:
            raise ValueError(
                "ImaginationActorLoss(use_reinforce=False) trains the actor through its sampled actions, and "
                f"the actions of {type(self.actor_model).__name__} carry no gradient (its distribution has no "
                "rsample, or its parameters are frozen); use use_reinforce=True (REINFORCE)."
            )
        return imagined, actions

    def _discount_weights(self, continuation: torch.Tensor, lambda_target: torch.Tensor) -> torch.Tensor:
        """``w_k = prod_{j<=k} gamma * c_j``, ``(N, H, 1)``, detached; ``w_0 = c_0`` without ``discount_first_step``."""
        if not self.discount_loss:
            return torch.ones_like(lambda_target)
        gamma = self.value_estimator.gamma.to(lambda_target)
        root = continuation[..., :-1, :].detach()
        first = gamma * root[..., :1, :] if self.discount_first_step else root[..., :1, :]
        return torch.cat([first, gamma * root[..., 1:, :]], -2).cumprod(-2)

    def _imagined_data(self, imagined, actions, continuation, lambda_target, discount, modelled) -> TensorDictBase:
        """TorchRL's ``fake_data`` ``[N, H]``, detached, less what the actor writes (:meth:`_actor_terms` adds it)."""
        keys = self.tensor_keys
        batch = (*imagined.batch_size[:-1], self.imagination_horizon)
        flags = {keys.done: torch.zeros(*batch, 1, dtype=torch.bool, device=actions.device)}
        flags[keys.terminated] = torch.zeros_like(flags[keys.done])
        data = TensorDict(
            {
                keys.state: imagined.get(keys.state)[..., :-1, :],
                keys.belief: imagined.get(keys.belief)[..., :-1, :],
                keys.action: actions,
                **flags,
                "lambda_target": lambda_target,
                keys.discount_weight: discount,
                "next": {
                    keys.state: imagined.get(keys.state)[..., 1:, :],
                    keys.belief: imagined.get(keys.belief)[..., 1:, :],
                    keys.reward: imagined.get(keys.reward)[..., 1:, :],
                    **{key: flag.clone() for key, flag in flags.items()},
                },
            },
            batch_size=batch,
        ).detach()
        if modelled:  # as TorchRL's: continuation entries only when they are modelled
            data.set(keys.continuation, continuation[..., :-1, :].detach())
            data.set(("next", keys.continuation), continuation[..., 1:, :].detach())
        return data

    def _actor_terms(self, data: TensorDictBase, lambda_target, baseline, discount, return_scale):
        """``(loss without entropy, policy)``; writes the actor's entries (``loc``, ..., log-prob) into ``data``."""
        actor = self.actor_model
        inputs = data.select(*actor.in_keys, strict=False)
        # The graph of the policy at the stopped states: REINFORCE's score and the entropy.
        policy = actor.get_dist(inputs)
        action = data.get(self.tensor_keys.action)
        log_prob = policy.log_prob(action)
        data.update(inputs.exclude(*actor.in_keys).detach())
        # The log-probability the actor writes (tensordict's ``log_prob_key`` of a sequence raises).
        written = [key for key in getattr(actor, "log_prob_keys", ()) if key in actor.out_keys]
        if len(written) == 1:
            data.set(written[0], log_prob.detach())
        if self.use_reinforce:
            advantage = (lambda_target - baseline) / return_scale
            return -(discount * _align(log_prob, lambda_target) * advantage).mean(), policy
        # Pathwise: the gradient of the returns through the imagined rollout.
        return -(discount * lambda_target / return_scale).mean(), policy

    def forward(self, tensordict: TensorDictBase) -> tuple[TensorDictBase, TensorDictBase]:
        keys = self.tensor_keys
        expected = {keys.state: (None, "float"), keys.belief: (None, "float")}
        transition = self.__dict__["_transition"]
        if isinstance(transition, RSSMPriorV3):
            size = transition.num_categoricals * transition.num_classes
            expected = {keys.state: ([(size,)], "float"), keys.belief: ([(transition.rnn_hidden_dim,)], "float")}
        check_entries(tensordict, expected, owner=type(self).__name__)
        with phase_scope("imagination"):
            imagined, actions = self._imagine(tensordict.get(keys.state).detach(), tensordict.get(keys.belief).detach())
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
        discount = self._discount_weights(continuation, lambda_target)
        data = self._imagined_data(imagined, actions, continuation, lambda_target, discount, modelled)
        return_scale = self._return_scale(lambda_target)
        actor_loss, policy = self._actor_terms(data, lambda_target, value[..., :-1, :], discount, return_scale)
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
                "continuation_mean": continuation[..., 1:, :].mean().detach(),
            }
        )
        return losses, data
