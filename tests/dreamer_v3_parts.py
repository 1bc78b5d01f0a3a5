"""A DreamerV3 learner wired as TorchRL's own script wires it, from TorchRL's public classes only.

TorchRL's ``sota-implementations/dreamer_v3/dreamer_v3.py`` (torchrl 0.14.1) builds,
for vector observations: a symlog + ``DreamerV3MLP`` encoder, ``RSSMRolloutV3`` over
``RSSMPriorV3`` / ``RSSMPosteriorV3``, an MLP decoder (symexp of its output at
``reco_pixels``), a two-hot reward head that also writes the decoded ``reward``, a
continue head; an imagination env whose transition is the prior inside a one-module
``TensorDictSequential``; a sigmoid continuation model; a tanh-normal actor and a
two-hot critic. The functions here build the same wiring at tiny sizes (written for
these tests, not copied), so the tests can put our losses where the script puts
TorchRL's. :data:`SIZES` holds the widths.
"""

from __future__ import annotations

from types import SimpleNamespace

import torch
from tensordict import TensorDict
from tensordict.nn import (
    InteractionType,
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    TensorDictSequential,
)
from torchrl.data import Unbounded
from torchrl.envs import TransformedEnv
from torchrl.envs.model_based.dreamer import DreamerEnv
from torchrl.envs.transforms import TensorDictPrimer
from torchrl.modules import (
    DreamerV3MLP,
    RSSMPosteriorV3,
    RSSMPriorV3,
    RSSMRolloutV3,
    SymExpTwoHot,
    TanhNormal,
    WorldModelWrapper,
)
from torchrl.objectives import symexp, symlog

from torchrl_r2.modules import Projector

#: Tiny widths: S x K categoricals, belief D, MLP width, embedding E, two-hot bins.
SIZES = SimpleNamespace(categoricals=4, classes=4, belief=16, hidden=32, embed=16, bins=41)
STATE = SIZES.categoricals * SIZES.classes
_POSTERIOR_FEATURES = [("next", "state"), ("next", "belief")]


def _mlp(inputs: int, outputs: int, **kwargs) -> DreamerV3MLP:
    return DreamerV3MLP(inputs, outputs, depth=1, num_cells=SIZES.hidden, **kwargs)


def nets(observation_dim: int, action_dim: int) -> SimpleNamespace:
    """Every network of the learner, as plain modules (shared by the TensorDict views below)."""
    features = STATE + SIZES.belief
    return SimpleNamespace(
        encoder=_mlp(observation_dim, SIZES.embed),
        prior=RSSMPriorV3(
            action_shape=torch.Size([action_dim]),
            action_dim=action_dim,
            hidden_dim=SIZES.hidden,
            rnn_hidden_dim=SIZES.belief,
            num_categoricals=SIZES.categoricals,
            num_classes=SIZES.classes,
            unimix=0.01,
        ),
        posterior=RSSMPosteriorV3(
            hidden_dim=SIZES.hidden,
            num_categoricals=SIZES.categoricals,
            num_classes=SIZES.classes,
            rnn_hidden_dim=SIZES.belief,
            obs_embed_dim=SIZES.embed,
            unimix=0.01,
            use_rms_norm=True,
        ),
        decoder=_mlp(features, observation_dim),
        projector=Projector(STATE, SIZES.belief, SIZES.embed),
        reward=_mlp(features, SIZES.bins, outscale=0.0),
        two_hot=SymExpTwoHot(SIZES.bins),
        cont=_mlp(features, 1),
        actor=_mlp(features, 2 * action_dim, outscale=0.01),
        value=_mlp(features, SIZES.bins, outscale=0.0),
    )


def world_model(parts: SimpleNamespace, *, decoder: bool = True, projector: bool = False) -> TensorDictSequential:
    """Encoder, RSSM rollout, then (``decoder``) the decoder and (``projector``) the projector, reward, continue.

    The projector stands where the script's decoder stands: after the rollout,
    reading ``("next", "state")`` and ``("next", "belief")`` and writing ``("next", "projection")``.
    """
    encoder = TensorDictSequential(
        TensorDictModule(symlog, in_keys=[("next", "observation")], out_keys=[("next", "symlog_observation")]),
        TensorDictModule(
            parts.encoder, in_keys=[("next", "symlog_observation")], out_keys=[("next", "encoded_latents")]
        ),
    )
    rollout = RSSMRolloutV3(
        TensorDictModule(
            parts.prior,
            in_keys=["state", "belief", "action"],
            out_keys=[("next", "prior_logits"), ("next", "state"), ("next", "belief")],
        ),
        TensorDictModule(
            parts.posterior,
            in_keys=[("next", "belief"), ("next", "encoded_latents")],
            out_keys=[("next", "posterior_logits"), ("next", "state")],
        ),
    )
    heads = []
    if decoder:
        heads += [
            TensorDictModule(parts.decoder, in_keys=_POSTERIOR_FEATURES, out_keys=[("next", "reco_symlog")]),
            TensorDictModule(symexp, in_keys=[("next", "reco_symlog")], out_keys=[("next", "reco_pixels")]),
        ]
    if projector:
        heads.append(TensorDictModule(parts.projector, in_keys=_POSTERIOR_FEATURES, out_keys=[("next", "projection")]))
    heads += [
        TensorDictModule(parts.reward, in_keys=_POSTERIOR_FEATURES, out_keys=[("next", "reward_logits")]),
        TensorDictModule(parts.two_hot, in_keys=[("next", "reward_logits")], out_keys=[("next", "reward")]),
        TensorDictModule(parts.cont, in_keys=_POSTERIOR_FEATURES, out_keys=[("next", "continue_pred")]),
    ]
    return TensorDictSequential(encoder, rollout, *heads)


def sample(observation_dim: int, action_dim: int, batch: int = 3, length: int = 5, seed: int = 0) -> TensorDict:
    """A replay sample as the script feeds its model loss: ``[B, T]``, zero ``state`` / ``belief``."""
    generator = torch.Generator().manual_seed(seed)
    is_init = torch.zeros(batch, length, 1, dtype=torch.bool)
    is_init[:, 0] = True
    terminated = torch.zeros(batch, length, 1, dtype=torch.bool)
    terminated[0, -1] = True
    return TensorDict(
        {
            "state": torch.zeros(batch, length, STATE),
            "belief": torch.zeros(batch, length, SIZES.belief),
            "action": torch.rand(batch, length, action_dim, generator=generator) * 2 - 1,
            "is_init": is_init,
            "next": {
                "observation": torch.randn(batch, length, observation_dim, generator=generator) * 3,
                "reward": torch.randn(batch, length, 1, generator=generator) * 4,
                "terminated": terminated,
            },
        },
        [batch, length],
    )


class _TanhNormalParameters(torch.nn.Module):
    """The actor MLP's output as a tanh-normal's location and a bounded scale."""

    def __init__(self, mlp: torch.nn.Module):
        super().__init__()
        self.mlp = mlp

    def forward(self, state: torch.Tensor, belief: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, scale = self.mlp(state, belief).chunk(2, -1)
        return loc, 0.1 + 0.9 * torch.sigmoid(scale + 2.0)


def actor(parts: SimpleNamespace) -> ProbabilisticTensorDictSequential:
    """The imagination actor: ``(state, belief) -> action`` with its log-probability."""
    return ProbabilisticTensorDictSequential(
        TensorDictModule(_TanhNormalParameters(parts.actor), in_keys=["state", "belief"], out_keys=["loc", "scale"]),
        ProbabilisticTensorDictModule(
            in_keys=["loc", "scale"],
            out_keys=["action"],
            default_interaction_type=InteractionType.RANDOM,
            distribution_class=TanhNormal,
            return_log_prob=True,
            log_prob_key="action_log_prob",
        ),
    )


def value(parts: SimpleNamespace) -> TensorDictSequential:
    """The critic: two-hot logits and the decoded ``state_value``."""
    return TensorDictSequential(
        TensorDictModule(parts.value, in_keys=["state", "belief"], out_keys=["state_value_logits"]),
        TensorDictModule(SymExpTwoHot(SIZES.bins), in_keys=["state_value_logits"], out_keys=["state_value"]),
    )


def continuation(parts: SimpleNamespace) -> TensorDictSequential:
    """``continuation = sigmoid(continue head)`` of an imagined state."""
    return TensorDictSequential(
        TensorDictModule(parts.cont, in_keys=["state", "belief"], out_keys=["continue_logits"]),
        TensorDictModule(torch.nn.Sigmoid(), in_keys=["continue_logits"], out_keys=["continuation"]),
    )


def acting_policy(parts: SimpleNamespace) -> TensorDictSequential:
    """The collector's policy: filter the observation into the posterior state, act, step the belief."""
    return TensorDictSequential(
        TensorDictModule(symlog, in_keys=["observation"], out_keys=["symlog_observation"]),
        TensorDictModule(parts.encoder, in_keys=["symlog_observation"], out_keys=["encoded_latents"]),
        TensorDictModule(parts.posterior, in_keys=["belief", "encoded_latents"], out_keys=["_", "state"]),
        actor(parts),
        TensorDictModule(parts.prior, in_keys=["state", "belief", "action"], out_keys=["_", "_", ("next", "belief")]),
    )


def with_recurrent_state(env: TransformedEnv) -> TransformedEnv:
    """``env`` with zero ``state`` / ``belief`` entries primed at reset (a transform appended in place)."""
    env.append_transform(
        TensorDictPrimer(random=False, default_value=0, state=Unbounded(STATE), belief=Unbounded(SIZES.belief))
    )
    return env


def imagination_env(parts: SimpleNamespace, real_env) -> DreamerEnv:
    """A ``DreamerEnv`` over the prior (in a one-module ``TensorDictSequential``) and the reward head."""
    transition = TensorDictSequential(
        TensorDictModule(parts.prior, in_keys=["state", "belief", "action"], out_keys=["_", "state", "belief"])
    )
    reward = TensorDictSequential(
        TensorDictModule(parts.reward, in_keys=["state", "belief"], out_keys=["reward_logits"]),
        TensorDictModule(parts.two_hot, in_keys=["reward_logits"], out_keys=["reward"]),
    )
    env = DreamerEnv(
        world_model=WorldModelWrapper(transition, reward),
        prior_shape=torch.Size([STATE]),
        belief_shape=torch.Size([SIZES.belief]),
    )
    env.set_specs_from_env(with_recurrent_state(real_env))
    return env
