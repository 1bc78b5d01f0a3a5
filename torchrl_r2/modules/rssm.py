"""TorchRL's DreamerV3 RSSM with a choice of straight-through estimator for its latents.

Why these subclasses: TorchRL's :class:`~torchrl.modules.RSSMPriorV3`,
:class:`~torchrl.modules.RSSMPosteriorV3` and :class:`~torchrl.modules.RSSMRolloutV3`
sample every latent with DreamerV3's ``one_hot + p - sg(p)``; the authors' code uses
a Gumbel-softmax straight-through sample (:mod:`torchrl_r2.modules.distributions`).
:class:`R2RSSMPrior` and :class:`R2RSSMPosterior` keep TorchRL's parameters,
state-dict keys and call signatures and sample with the estimator they are built
with (``straight_through``), wherever they run: the training rollout, imagination
(the prior's ``forward``) and acting (``RSSMStateEstimatorV3`` calls the posterior's
``forward``). :class:`R2RSSMRollout` is TorchRL's rollout whose tensor fast path
accepts them (TorchRL's takes it only for its exact classes) and samples the
posterior with their estimator. The training prior's logits feed the KL, its sample
is never used, so the rollout draws noise for the posterior only.

The subclasses reuse TorchRL 0.14.1's internal steps (``_belief_and_logits``,
``_logits``, the rollout's ``_step``) and override its private hooks (``_update_belief``,
``_check_fast_path``, ``_loop``, ``_scan``), all through the public names of
:mod:`torchrl_r2._torchrl_compat`; ``tests/modules/test_rssm.py`` pins the logits and
beliefs to TorchRL's and the loop to the scan.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict.utils import unravel_key

from torchrl_r2._torchrl_compat import RSSMPosteriorHooks, RSSMPriorHooks, RSSMRolloutHooks
from torchrl_r2.cells import get_cell
from torchrl_r2.modules.block_gru import block_gru_action_features, block_gru_update
from torchrl_r2.modules.distributions import STRAIGHT_THROUGH

__all__ = ["R2RSSMPosterior", "R2RSSMPrior", "R2RSSMRollout"]

# Positions of the prior and posterior logits ([..., S, K]) among the rollout's seven
# outputs; the other five are [..., features].
_LOGITS = (3, 4)


def _time_dim(index: int) -> int:
    return -3 if index in _LOGITS else -2


class _StraightThroughSampler:
    """The estimator a prior or posterior samples its categorical state with."""

    num_categoricals: int
    num_classes: int
    unimix: float

    def _set_straight_through(self, straight_through: str) -> None:
        if straight_through not in STRAIGHT_THROUGH:
            raise ValueError(
                f"straight_through={straight_through!r} is unknown; choose one of {tuple(STRAIGHT_THROUGH)}."
            )
        self.straight_through = straight_through

    def sample_state(self, logits: torch.Tensor, noise: torch.Tensor | None = None) -> torch.Tensor:
        """Straight-through one-hot sample of ``logits`` ``[..., S, K]``, flattened to ``[..., S*K]``.

        ``noise`` is the estimator's (:meth:`draw_noise`); drawn here when ``None``.
        """
        state = STRAIGHT_THROUGH[self.straight_through].sample(logits, self.unimix, noise)
        return state.flatten(-2)

    def draw_noise(self, shape: tuple[int, ...], device: torch.device) -> torch.Tensor:
        """The estimator's noise for logits of ``shape`` ``[..., S, K]``."""
        return STRAIGHT_THROUGH[self.straight_through].noise(shape, device=device)


class R2RSSMPrior(_StraightThroughSampler, RSSMPriorHooks):
    """:class:`~torchrl.modules.RSSMPriorV3` sampling its state with a chosen straight-through estimator.

    Args and keyword args are those of ``RSSMPriorV3`` (same parameters and
    state-dict keys), plus:

    Keyword Args:
        straight_through (str, optional): A key of
            :data:`~torchrl_r2.modules.distributions.STRAIGHT_THROUGH`: ``"gumbel"``
            (the authors' Gumbel-softmax sample of the unimix distribution) or
            ``"probs"`` (DreamerV3's, TorchRL's). Defaults to ``"gumbel"``.

    ``forward(state, belief, action)`` returns ``(prior_logits [..., S, K], state
    [..., S*K], belief [..., D])`` as TorchRL's does.

    Examples:
        >>> import torch
        >>> from torchrl_r2.modules.rssm import R2RSSMPrior
        >>> prior = R2RSSMPrior(action_shape=(2,), action_dim=2, hidden_dim=8, rnn_hidden_dim=8,
        ...                     num_categoricals=3, num_classes=4, unimix=0.01)
        >>> logits, state, belief = prior(torch.zeros(5, 12), torch.zeros(5, 8), torch.zeros(5, 2))
        >>> logits.shape, state.shape, state.reshape(5, 3, 4).sum(-1).unique()
        (torch.Size([5, 3, 4]), torch.Size([5, 12]), tensor([1.], grad_fn=<Unique2Backward0>))
    """

    def __init__(self, *args, straight_through: str = "gumbel", **kwargs):
        super().__init__(*args, **kwargs)
        self._set_straight_through(straight_through)

    def forward(
        self, state: torch.Tensor, belief: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        # (..., S, K), (..., D)
        prior_logits, belief = self.belief_and_logits(state, belief, action)
        return prior_logits, self.sample_state(prior_logits), belief

    def update_belief(self, state: torch.Tensor, belief: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """TorchRL's belief update; the block GRU's through :mod:`~torchrl_r2.modules.block_gru` (same values)."""
        if self.recurrent_model != "block_gru":
            return super().update_belief(state, belief, action)
        if not action.is_floating_point():
            action = action.to(belief.dtype)
        return block_gru_update(self.rnn, state, belief, block_gru_action_features(self.rnn, action))

    def logits_of(self, belief: torch.Tensor) -> torch.Tensor:
        """The prior logits of beliefs, for any leading dims (the training rollout passes all ``T`` at once).

        Args:
            belief (torch.Tensor): ``[..., D]``.

        Returns:
            ``[..., S, K]`` raw logits, those of :meth:`forward` for the same belief.

        Examples:
            >>> import torch
            >>> from torchrl_r2.modules.rssm import R2RSSMPrior
            >>> prior = R2RSSMPrior(action_shape=(2,), action_dim=2, hidden_dim=8, rnn_hidden_dim=8,
            ...                     num_categoricals=3, num_classes=4, recurrent_model="block_gru", num_blocks=2)
            >>> prior.logits_of(torch.randn(2, 5, 8)).shape
            torch.Size([2, 5, 3, 4])
        """
        logits = self.rnn_to_prior_projector(belief)
        return logits.view(*logits.shape[:-1], self.num_categoricals, self.num_classes)


class R2RSSMPosterior(_StraightThroughSampler, RSSMPosteriorHooks):
    """:class:`~torchrl.modules.RSSMPosteriorV3` sampling its state with a chosen straight-through estimator.

    Args and keyword args are those of ``RSSMPosteriorV3`` (same parameters and
    state-dict keys), plus ``straight_through`` as in :class:`R2RSSMPrior`
    (default ``"gumbel"``).

    ``forward(belief, obs_embedding)`` returns ``(posterior_logits [..., S, K],
    state [..., S*K])`` as TorchRL's does.

    Examples:
        >>> import torch
        >>> from torchrl_r2.modules.rssm import R2RSSMPosterior
        >>> posterior = R2RSSMPosterior(hidden_dim=8, num_categoricals=3, num_classes=4,
        ...                             rnn_hidden_dim=8, obs_embed_dim=6, straight_through="probs")
        >>> logits, state = posterior(torch.zeros(5, 8), torch.zeros(5, 6))
        >>> logits.shape, state.shape, posterior.straight_through
        (torch.Size([5, 3, 4]), torch.Size([5, 12]), 'probs')
    """

    def __init__(self, *args, straight_through: str = "gumbel", **kwargs):
        super().__init__(*args, **kwargs)
        self._set_straight_through(straight_through)

    def forward(self, belief: torch.Tensor, obs_embedding: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # (..., S, K)
        posterior_logits = self.raw_logits(belief, obs_embedding)
        return posterior_logits, self.sample_state(posterior_logits)

    def embedding_part(self, obs_embedding: torch.Tensor) -> torch.Tensor:
        """The first layer's embedding half plus its bias, for any leading dims.

        ``linear([h, e]) = W_h h + (W_e e + b)``: a rollout computes the bracket for
        all steps before its loop and :meth:`logits_from_part` adds ``W_h h`` per step.

        Args:
            obs_embedding (torch.Tensor): ``[..., E]``.

        Returns:
            ``[..., hidden]``: ``W_e e + b``.

        Examples:
            >>> import torch
            >>> from torchrl_r2.modules.rssm import R2RSSMPosterior
            >>> posterior = R2RSSMPosterior(hidden_dim=8, num_categoricals=3, num_classes=4,
            ...                             rnn_hidden_dim=8, obs_embed_dim=6, use_rms_norm=True)
            >>> belief, embedding = torch.randn(5, 8), torch.randn(5, 6)
            >>> split = posterior.logits_from_part(belief, posterior.embedding_part(embedding))
            >>> torch.allclose(split, posterior.raw_logits(belief, embedding), atol=1e-6)
            True
        """
        first = self.obs_rnn_to_post_projector[0]
        return F.linear(obs_embedding, first.weight[:, -obs_embedding.shape[-1] :], first.bias)

    def belief_weight(self, belief_dim: int) -> torch.Tensor:
        """``W_h``, the first layer's belief columns ``[hidden, D]`` (a view of its weight), ``D = belief_dim``.

        A rollout takes it once and hands it to every step's :meth:`logits_from_part`:
        the backward pass then writes the weight's gradient through one slice, not one
        per step (a zero-fill, a copy and an accumulation of the whole weight each).
        """
        first = self.obs_rnn_to_post_projector[0]
        return first.weight[:, :belief_dim]

    def logits_from_part(
        self, belief: torch.Tensor, embedding_part: torch.Tensor, belief_weight: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The posterior logits from a belief and its step's :meth:`embedding_part` (example there).

        Args:
            belief (torch.Tensor): ``[..., D]``.
            embedding_part (torch.Tensor): ``[..., hidden]``, :meth:`embedding_part` of the step's embedding.
            belief_weight (torch.Tensor, optional): :meth:`belief_weight`, taken once per rollout;
                by default sliced here.

        Returns:
            ``[..., S, K]`` raw logits, :meth:`forward`'s up to float reassociation.
        """
        if belief_weight is None:
            belief_weight = self.belief_weight(belief.shape[-1])
        hidden = embedding_part + F.linear(belief, belief_weight)
        logits = self.obs_rnn_to_post_projector[1:](hidden)
        return logits.view(*logits.shape[:-1], self.num_categoricals, self.num_classes)


class R2RSSMRollout(RSSMRolloutHooks):
    """:class:`~torchrl.modules.RSSMRolloutV3` over :class:`R2RSSMPrior` / :class:`R2RSSMPosterior`.

    Same arguments, keys and outputs as TorchRL's rollout. With TorchRL's standard
    key wiring and our two modules it runs the tensor fast path (explicit loop, or
    the higher-order scan that ``compile_rollout("scan")`` selects): the noise of
    all ``T`` posterior samples is drawn before the loop, and each posterior state
    is the posterior module's estimator applied to its logits. The prior is not
    sampled (only its logits are used). Any other wiring takes TorchRL's
    TensorDict path, which calls the modules' ``forward``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl_r2.modules.rssm import R2RSSMPosterior, R2RSSMPrior, R2RSSMRollout
        >>> prior = TensorDictModule(
        ...     R2RSSMPrior(action_shape=(2,), action_dim=2, hidden_dim=8, rnn_hidden_dim=8,
        ...                 num_categoricals=3, num_classes=4),
        ...     in_keys=["state", "belief", "action"],
        ...     out_keys=[("next", "prior_logits"), ("next", "state"), ("next", "belief")])
        >>> posterior = TensorDictModule(
        ...     R2RSSMPosterior(hidden_dim=8, num_categoricals=3, num_classes=4,
        ...                     rnn_hidden_dim=8, obs_embed_dim=6),
        ...     in_keys=[("next", "belief"), ("next", "encoded_latents")],
        ...     out_keys=[("next", "posterior_logits"), ("next", "state")])
        >>> rollout = R2RSSMRollout(prior, posterior)
        >>> td = TensorDict({"state": torch.zeros(2, 5, 12), "belief": torch.zeros(2, 5, 8),
        ...                  "action": torch.zeros(2, 5, 2),
        ...                  "next": {"encoded_latents": torch.randn(2, 5, 6)}}, [2, 5])
        >>> rollout.tensor_path, rollout(td)["next", "state"].shape
        (True, torch.Size([2, 5, 12]))
    """

    def takes_tensor_path(self) -> bool:
        """``True`` for our two modules with TorchRL's standard DreamerV3 key wiring."""
        prior = getattr(self.rssm_prior, "module", None)
        posterior = getattr(self.rssm_posterior, "module", None)
        if not (isinstance(prior, R2RSSMPrior) and isinstance(posterior, R2RSSMPosterior)):
            return False
        # The tensor path calls the modules by position: only the action key is free.
        wiring = [
            list(map(unravel_key, keys))
            for keys in (
                self.rssm_prior.in_keys,
                self.rssm_prior.out_keys,
                self.rssm_posterior.in_keys,
                self.rssm_posterior.out_keys,
            )
        ]
        return wiring == [
            ["state", "belief", self.action_key],
            [("next", "prior_logits"), ("next", "state"), ("next", "belief")],
            [("next", "belief"), ("next", "encoded_latents")],
            [("next", "posterior_logits"), ("next", "state")],
        ]

    def _noise(self, action: torch.Tensor) -> torch.Tensor:
        """``(T, *batch, ...)`` noise of every posterior sample of the sequence."""
        posterior = self.rssm_posterior.module
        shape = (action.shape[-2], *action.shape[:-2], posterior.num_categoricals, posterior.num_classes)
        return posterior.draw_noise(shape, action.device)

    def _sampled_step(self, step, state, belief, action_t, embedding_t, reset_t, noise_t):
        """One step and its posterior sample: the next ``(state, belief)`` and the seven outputs."""
        masked_state, masked_belief, action_t, prior_logits, belief, posterior_logits = step(
            state, belief, action_t, embedding_t, reset_t
        )
        state = self.rssm_posterior.module.sample_state(posterior_logits, noise_t)
        outputs = (masked_state, masked_belief, action_t, prior_logits, posterior_logits, state, belief)
        return state, belief, outputs

    def loop(self, state, belief, action, embedding, reset):
        """The recurrence as an explicit loop (TorchRL's outputs, in its order)."""
        prior = self.rssm_prior.module
        posterior_first = self.rssm_posterior.module.obs_rnn_to_post_projector[0]
        if (
            self.compiled_step is None
            and prior.recurrent_model == "block_gru"
            and isinstance(posterior_first, torch.nn.Linear)
            and posterior_first.in_features == belief.shape[-1] + embedding.shape[-1]
        ):
            return self._lean_loop(state, belief, action, embedding, reset)
        return self._stepwise_loop(state, belief, action, embedding, reset)

    def _lean_loop(self, state, belief, action, embedding, reset):
        """The loop with everything that does not depend on the recurrence taken out of it.

        Before the loop, for all ``T`` steps at once: the reset mask of the
        actions, their block-GRU projection and the embedding half of the
        posterior's first layer. After it: the prior logits of all beliefs (the
        training rollout never samples the prior). The loop itself runs the block
        GRU, the rest of the posterior and its sample. Same maths as TorchRL's
        step; the batched matrix products sum in another order.
        """
        prior, posterior = self.rssm_prior.module, self.rssm_posterior.module
        if not action.is_floating_point():
            action = action.to(belief.dtype)
        zero = belief.new_zeros(())
        # (*batch, T, A) and, time first, (T, *batch, hidden) x 2
        masked_actions = torch.where(reset, zero.to(action.dtype), action)
        # Unbound rather than indexed per step: one stack backward instead of a zero-fill, a copy
        # and an accumulation per step.
        action_features = block_gru_action_features(prior.rnn, masked_actions).movedim(-2, 0).unbind(0)
        embedding_parts = posterior.embedding_part(embedding.movedim(-2, 0).contiguous()).unbind(0)
        # (T, *batch, 1): 0 at an episode start, where the state and belief from before are dropped
        keep = (~reset).to(belief.dtype).movedim(-2, 0).unbind(0)
        noise = self._noise(action).unbind(0)
        belief_weight = posterior.belief_weight(belief.shape[-1])
        # The compiled cell (regional compilation) or the eager step: one graph for every t >= 1. The
        # first step runs eagerly: its input state carries no gradient, which would be a second graph.
        cell = get_cell(self, "posterior_step") or self.posterior_step
        outputs = []
        for t in range(action.shape[-2]):
            step = cell if t else self.posterior_step
            output = step(state, belief, keep[t], action_features[t], embedding_parts[t], noise[t], belief_weight)
            state, belief = output[3], output[4]
            outputs.append(output)
        input_states, input_beliefs, posterior_logits, states, beliefs = (
            torch.stack(values, _time_dim(index)) for index, values in zip((0, 1, 3, 5, 6), zip(*outputs))
        )
        return (
            input_states,
            input_beliefs,
            masked_actions,
            prior.logits_of(beliefs),
            posterior_logits,
            states,
            beliefs,
        )

    def posterior_step(self, state, belief, keep, action_features, embedding_part, noise, belief_weight=None):
        """One step of the lean training loop: mask, block GRU, posterior logits and sample.

        The per-step cell that regional compilation compiles
        (:func:`~torchrl_r2.regional_compile.compile_cells`; the lean loop runs for the block
        GRU, the default ``recurrent_model``, without ``compile_rollout``): all its inputs
        are ``[*batch, ...]`` tensors of one step, so one graph serves every ``t``.

        Args:
            state (torch.Tensor): ``[*batch, S*K]`` state before the step.
            belief (torch.Tensor): ``[*batch, D]`` belief before the step.
            keep (torch.Tensor): ``[*batch, 1]``, ``0`` at an episode start (drops state and belief).
            action_features (torch.Tensor): ``[*batch, hidden]``, the block GRU's action projection.
            embedding_part (torch.Tensor): ``[*batch, hidden]``,
                :meth:`R2RSSMPosterior.embedding_part` of the step's embedding.
            noise (torch.Tensor): ``[*batch, S, K]``, the posterior estimator's noise.
            belief_weight (torch.Tensor, optional): :meth:`R2RSSMPosterior.belief_weight`, taken
                once per rollout (by default sliced in the step).

        Returns:
            ``(masked_state, masked_belief, posterior_logits [*batch, S, K], state, belief)``.

        Examples:
            >>> import torch
            >>> from torchrl_r2 import R2DreamerConfig, make_agent
            >>> from torchrl_r2.modules.block_gru import block_gru_action_features
            >>> agent = make_agent(R2DreamerConfig(size="tiny"), action_dim=1)
            >>> rollout, nets = agent.loss_module.model_loss.world_model[1], agent.nets  # encoder, rollout, ...
            >>> prior, posterior = rollout.rssm_prior.module, rollout.rssm_posterior.module
            >>> n, hidden = 2, posterior.obs_rnn_to_post_projector[0].out_features
            >>> noise = posterior.draw_noise((n, posterior.num_categoricals, posterior.num_classes), "cpu")
            >>> out = rollout.posterior_step(
            ...     torch.zeros(n, nets.state_dim), torch.zeros(n, nets.belief_dim), torch.ones(n, 1),
            ...     block_gru_action_features(prior.rnn, torch.zeros(n, 1)), torch.zeros(n, hidden), noise)
            >>> out[2].shape == (n, posterior.num_categoricals, posterior.num_classes)
            True
            >>> out[3].shape == (n, nets.state_dim)
            True
        """
        prior, posterior = self.rssm_prior.module, self.rssm_posterior.module
        # A product, not TorchRL's ``where``: the same values for finite states (one kernel less backward)
        state, belief = state * keep, belief * keep
        masked_state, masked_belief = state, belief
        belief = block_gru_update(prior.rnn, state, belief, action_features)
        logits = posterior.logits_from_part(belief, embedding_part, belief_weight)
        state = posterior.sample_state(logits, noise)
        return masked_state, masked_belief, logits, state, belief

    def _stepwise_loop(self, state, belief, action, embedding, reset):
        """TorchRL's step in a loop (a compiled step, or modules the lean loop does not know)."""
        step = self.compiled_step or self.torchrl_step
        noise = self._noise(action)
        outputs = []
        for t in range(action.shape[-2]):
            state, belief, output = self._sampled_step(
                step, state, belief, action[..., t, :], embedding[..., t, :], reset[..., t, :], noise[t]
            )
            outputs.append(output)
        return tuple(torch.stack(values, _time_dim(i)) for i, values in enumerate(zip(*outputs)))

    def scan(self, state, belief, action, embedding, reset, *, unroll: int = 1):
        """The recurrence as one higher-order scan, ``unroll`` steps per scan iteration."""
        from hoptorch import scan  # TorchRL's scan backend (a TorchRL dependency)

        if not isinstance(unroll, int) or isinstance(unroll, bool) or unroll < 1:
            raise ValueError(f"unroll must be a positive integer, got {unroll!r}.")
        if not action.is_floating_point():
            action = action.to(belief.dtype)
        carry_dtypes = (state.dtype, belief.dtype)
        # (T, *batch, ...) each, padded to a multiple of ``unroll`` then (T / unroll, unroll, *batch, ...)
        inputs = (action.movedim(-2, 0), embedding.movedim(-2, 0), reset.movedim(-2, 0), self._noise(action))
        length = inputs[0].shape[0]
        padding = (-length) % unroll
        if padding:
            inputs = tuple(torch.cat((x, x.new_zeros((padding, *x.shape[1:])))) for x in inputs)
        inputs = tuple(x.reshape(-1, unroll, *x.shape[1:]) for x in inputs)

        def combine(carry, chunk):
            state, belief = carry
            outputs = []
            for index in range(unroll):
                step_inputs = (x[index] for x in chunk)
                state, belief, output = self._sampled_step(self.torchrl_step, state, belief, *step_inputs)
                # The scan operator refuses outputs that alias its inputs or carry.
                outputs.append(tuple(value.clone() for value in output))
            carry = (state.to(carry_dtypes[0]).clone(), belief.to(carry_dtypes[1]).clone())
            return carry, tuple(torch.stack(values) for values in zip(*outputs))

        _, output = scan(combine, (state, belief), inputs, dim=0)
        return tuple(value.flatten(0, 1)[:length].movedim(0, _time_dim(i)) for i, value in enumerate(output))
