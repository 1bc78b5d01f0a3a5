"""Modules and data for the scenarios of TorchRL's ``TestDreamerV3`` (``test_torchrl_dreamer_v3_scenarios.py``).

TorchRL's ``test/objectives/test_dreamer_v3.py`` (pytorch/rl main ae9719f, version
0.14.0) runs its DreamerV3 losses over a stub world model (a plain ``nn.Module``), an
imagination ``DreamerEnv`` over ``RSSMPriorV3`` and a tanh-normal actor. The builders
here make modules of the same kinds and sizes (written for these tests), with one
addition the R2-Dreamer loss needs: the stub also writes the image embedding and a
projection (``docs/torchrl_script.md``: a projector in the world model). TorchRL's loss
ignores both entries. :func:`doc_learner` builds the ``DreamerV3Loss`` learner of
TorchRL's docstring example (which its stepper's docstring trains), with either
TorchRL's model and actor losses or ours.

Shape letters: ``B`` batch, ``T`` time, ``S`` categoricals, ``K`` classes, ``D``
belief, ``E`` embedding, ``U`` reward bins, ``A`` actions.
"""

from __future__ import annotations

from types import SimpleNamespace

import torch
from tensordict import TensorDict
from tensordict.nn import (
    InteractionType,
    NormalParamExtractor,
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    TensorDictSequential,
)
from torch import nn
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.model_based.dreamer import DreamerEnv
from torchrl.envs.transforms import TensorDictPrimer, TransformedEnv
from torchrl.modules import (
    MLP,
    RSSMPosteriorV3,
    RSSMPriorV3,
    RSSMRolloutV3,
    SafeSequential,
    SymExpTwoHot,
    WorldModelWrapper,
)
from torchrl.modules.distributions.continuous import TanhNormal
from torchrl.modules.models.model_based import DreamerActor
from torchrl.objectives import DreamerV3Loss, DreamerV3ValueLoss, SoftUpdate
from torchrl.testing.mocking_classes import ContinuousActionConvMockEnv

#: TorchRL's test sizes (its images are 64 x 64; 16 x 16 keeps the convolutions cheap).
SIZES = SimpleNamespace(categoricals=4, classes=4, belief=8, action=3, bins=16, embed=16, image=(3, 16, 16))
STATE = SIZES.categoricals * SIZES.classes
B, T = 2, 3


def world_model_data() -> TensorDict:
    """A ``[B, T]`` replay sample: zero latents, images, actions, rewards, ``[B, T]`` flags."""
    return TensorDict(
        {
            "state": torch.zeros(B, T, STATE),
            "belief": torch.zeros(B, T, SIZES.belief),
            "pixels": torch.rand(B, T, *SIZES.image),
            "action": torch.randn(B, T, SIZES.action),
            "next": {
                "pixels": torch.rand(B, T, *SIZES.image),
                "reward": torch.randn(B, T, 1),
                "done": torch.zeros(B, T, dtype=torch.bool),
                "terminated": torch.zeros(B, T, dtype=torch.bool),
            },
        },
        [B, T],
    )


def actor_data() -> TensorDict:
    """``[B * T]`` start states of imagination."""
    return TensorDict({"state": torch.randn(B * T, STATE), "belief": torch.randn(B * T, SIZES.belief)}, [B * T])


def value_data() -> TensorDict:
    """``[B * T]`` states with a ``lambda_target``."""
    return actor_data().set("lambda_target", torch.randn(B * T, 1))


class StubWorldModel(nn.Module):
    """A plain module (no ``in_keys``) writing every entry the world-model losses read, under ``"next"``.

    ``prior_logits`` from the sample's latents, ``posterior_logits`` from the belief and
    the image embedding ``encoded_latents`` ``[B, T, E]``, ``reco_pixels`` (a decoder),
    ``projection`` ``[B, T, E]`` (a projector of the posterior logits and the belief),
    ``reward_logits`` ``[B, T, U]`` with the decoded ``reward`` (``two_hot``) or a scalar
    ``reward`` ``[B, T, 1]``.
    """

    def __init__(self, two_hot: bool = True):
        super().__init__()
        channels = SIZES.image[0]
        self.encoder = nn.Sequential(nn.Conv2d(channels, 8, 4, stride=2), nn.ReLU())
        self.embedding = nn.LazyLinear(SIZES.embed)
        self.decoder = nn.ConvTranspose2d(8, channels, 4, stride=2)
        self.prior = nn.Linear(STATE + SIZES.belief, STATE)
        self.posterior = nn.Linear(SIZES.belief + SIZES.embed, STATE)
        self.projector = nn.Linear(STATE + SIZES.belief, SIZES.embed, bias=False)
        self.reward = nn.Linear(STATE + SIZES.belief, SIZES.bins if two_hot else 1)
        self.two_hot = SymExpTwoHot(SIZES.bins) if two_hot else None

    def forward(self, tensordict: TensorDict) -> TensorDict:
        latents = torch.cat([tensordict["state"], tensordict["belief"]], -1)
        # (B*T, 8, h, w) features of the next image
        features = self.encoder(tensordict["next", "pixels"].flatten(0, 1))
        embedding = self.embedding(features.flatten(1)).unflatten(0, (B, T))
        posterior = self.posterior(torch.cat([tensordict["belief"], embedding], -1))
        grid = (B, T, SIZES.categoricals, SIZES.classes)
        reward = self.reward(latents)
        entries = {
            "prior_logits": self.prior(latents).reshape(grid),
            "posterior_logits": posterior.reshape(grid),
            "encoded_latents": embedding,
            "projection": self.projector(torch.cat([posterior, tensordict["belief"]], -1)),
            "reco_pixels": torch.sigmoid(self.decoder(features)).unflatten(0, (B, T)),
        }
        if self.two_hot is not None:
            entries["reward_logits"], reward = reward, self.two_hot(reward)
        for key, value in {**entries, "reward": reward}.items():
            tensordict.set(("next", key), value)
        return tensordict


def stub_world_model(two_hot: bool = True) -> StubWorldModel:
    """A :class:`StubWorldModel` with its lazy layer materialised."""
    model = StubWorldModel(two_hot)
    with torch.no_grad():
        model(world_model_data())
    return model


class WithContinueHead(nn.Module):
    """``world_model`` plus a continue logit ``("next", "continue_pred")`` ``[B, T]`` from the latents."""

    def __init__(self, world_model: nn.Module):
        super().__init__()
        self.world_model = world_model
        self.continue_head = nn.Linear(STATE + SIZES.belief, 1)

    def forward(self, tensordict: TensorDict) -> TensorDict:
        tensordict = self.world_model(tensordict)
        latents = torch.cat([tensordict["state"], tensordict["belief"]], -1)
        return tensordict.set(("next", "continue_pred"), self.continue_head(latents).squeeze(-1))


class LegacyRewardLogits(nn.Module):
    """``world_model`` with its reward logits moved to ``("next", "reward")`` (TorchRL's deprecated layout)."""

    def __init__(self, world_model: nn.Module):
        super().__init__()
        self.world_model = world_model

    def forward(self, tensordict: TensorDict) -> TensorDict:
        tensordict = self.world_model(tensordict)
        return tensordict.set(("next", "reward"), tensordict.pop(("next", "reward_logits")))


class NestedRewardLogits(nn.Module):
    """``world_model`` with its reward logits at ``("next", "predictions", "reward_logits")``."""

    def __init__(self, world_model: nn.Module):
        super().__init__()
        self.world_model = world_model

    def forward(self, tensordict: TensorDict) -> TensorDict:
        tensordict = self.world_model(tensordict)
        return tensordict.rename_key_(("next", "reward_logits"), ("next", "predictions", "reward_logits"))


class RSSMWorldModel(nn.Module):
    """TorchRL's ``RSSMPriorV3`` and ``RSSMPosteriorV3`` over one step, with an image encoder and decoder.

    Writes ``prior_logits``, ``posterior_logits``, ``encoded_latents``, ``projection``
    (of the posterior state), ``reco_pixels``, ``reward_logits`` and ``reward`` under
    ``"next"``; the prior and the posterior are ``self.prior`` and ``self.posterior``.
    """

    def __init__(self):
        super().__init__()
        self.prior = RSSMPriorV3(
            action_shape=torch.Size([SIZES.action]),
            hidden_dim=SIZES.belief,
            rnn_hidden_dim=SIZES.belief,
            num_categoricals=SIZES.categoricals,
            num_classes=SIZES.classes,
            action_dim=SIZES.action,
        )
        self.posterior = RSSMPosteriorV3(
            hidden_dim=SIZES.belief,
            num_categoricals=SIZES.categoricals,
            num_classes=SIZES.classes,
            rnn_hidden_dim=SIZES.belief,
            obs_embed_dim=SIZES.embed,
        )
        channels, height, width = SIZES.image
        self.encoder = nn.Sequential(
            nn.Conv2d(channels, 8, 4, stride=2), nn.ReLU(), nn.Flatten(), nn.LazyLinear(SIZES.embed)
        )
        self.decoder = nn.Sequential(nn.Linear(STATE, channels * height * width), nn.Unflatten(-1, SIZES.image))
        self.projector = nn.Linear(STATE, SIZES.embed, bias=False)
        self.reward = nn.Linear(STATE, SIZES.bins)
        self.two_hot = SymExpTwoHot(SIZES.bins)

    def forward(self, tensordict: TensorDict) -> TensorDict:
        flat = [tensordict[key].flatten(0, 1) for key in ("state", "belief", "action")]
        prior_logits, _, belief = self.prior(*flat)
        embedding = self.encoder(tensordict["next", "pixels"].flatten(0, 1))
        posterior_logits, state = self.posterior(belief, embedding)
        reward_logits = self.reward(state)
        entries = {
            "prior_logits": prior_logits,
            "posterior_logits": posterior_logits,
            "encoded_latents": embedding,
            "projection": self.projector(state),
            "reco_pixels": self.decoder(state),
            "reward_logits": reward_logits,
            "reward": self.two_hot(reward_logits),
        }
        for key, value in entries.items():
            tensordict.set(("next", key), value.unflatten(0, (B, T)))
        return tensordict


def rssm_world_model() -> RSSMWorldModel:
    """An :class:`RSSMWorldModel` with its lazy layer materialised."""
    model = RSSMWorldModel()
    with torch.no_grad():
        model(world_model_data())
    return model


def _mock_env() -> TransformedEnv:
    env = TransformedEnv(ContinuousActionConvMockEnv(pixel_shape=list(SIZES.image)))
    env.append_transform(
        TensorDictPrimer(random=False, default_value=0, state=Unbounded(STATE), belief=Unbounded(SIZES.belief))
    )
    return env


def imagination_env() -> DreamerEnv:
    """A ``DreamerEnv`` over ``RSSMPriorV3`` (in a one-module ``SafeSequential``) and an MLP reward, as TorchRL's."""
    real = _mock_env()
    prior = RSSMPriorV3(
        action_spec=real.action_spec,
        hidden_dim=SIZES.belief,
        rnn_hidden_dim=SIZES.belief,
        num_categoricals=SIZES.categoricals,
        num_classes=SIZES.classes,
        action_dim=real.action_spec.shape[0],
    )
    transition = SafeSequential(
        TensorDictModule(prior, in_keys=["state", "belief", "action"], out_keys=["_", "state", "belief"])
    )
    reward = TensorDictModule(
        MLP(out_features=1, depth=1, num_cells=8), in_keys=["state", "belief"], out_keys=["reward"]
    )
    env = DreamerEnv(
        world_model=WorldModelWrapper(transition, reward),
        prior_shape=torch.Size([STATE]),
        belief_shape=torch.Size([SIZES.belief]),
    )
    env.set_specs_from_env(real)
    with torch.no_grad():
        env.rollout(3)
    return env


def _materialised(module):
    with torch.no_grad():
        module(TensorDict({"state": torch.randn(1, 2, STATE), "belief": torch.randn(1, 2, SIZES.belief)}, [1]))
    return module


def actor(log_prob: bool = False) -> ProbabilisticTensorDictSequential:
    """A tanh-normal ``DreamerActor`` writing ``loc``, ``scale``, ``action`` (and ``action_log_prob``)."""
    actions = _mock_env().action_spec.shape[0]
    extra = {"return_log_prob": True, "log_prob_key": "action_log_prob"} if log_prob else {}
    return _materialised(
        ProbabilisticTensorDictSequential(
            TensorDictModule(
                DreamerActor(out_features=actions, depth=1, num_cells=8),
                in_keys=["state", "belief"],
                out_keys=["loc", "scale"],
            ),
            ProbabilisticTensorDictModule(
                in_keys=["loc", "scale"],
                out_keys=["action"],
                default_interaction_type=InteractionType.RANDOM,
                distribution_class=TanhNormal,
                **extra,
            ),
        )
    )


def value_model(bins: int | None = None):
    """An MLP critic: ``state_value``, or (``bins``) ``state_value_logits`` and the decoded ``state_value``."""
    if bins is None:
        head = TensorDictModule(
            MLP(out_features=1, depth=1, num_cells=8), in_keys=["state", "belief"], out_keys=["state_value"]
        )
        return _materialised(head)
    return _materialised(
        TensorDictSequential(
            TensorDictModule(
                MLP(out_features=bins, depth=1, num_cells=8),
                in_keys=["state", "belief"],
                out_keys=["state_value_logits"],
            ),
            TensorDictModule(SymExpTwoHot(bins), in_keys=["state_value_logits"], out_keys=["state_value"]),
        )
    )


class ConstantContinuation(nn.Module):
    """A continuation probability of ``0.5`` for every state, ``[..., 1]``."""

    def forward(self, state: torch.Tensor, belief: torch.Tensor) -> torch.Tensor:
        return state[..., :1] * 0 + 0.5


def _doc_world_model(prior: RSSMPriorV3, posterior: RSSMPosteriorV3, reward: nn.Module) -> TensorDictSequential:
    """Encoder, RSSM rollout, decoder, projector and a decoded reward over a 3-vector observation."""
    features = [("next", "state"), ("next", "belief")]
    return TensorDictSequential(
        TensorDictModule(nn.Linear(3, 8), in_keys=[("next", "observation")], out_keys=[("next", "encoded")]),
        RSSMRolloutV3(
            TensorDictModule(
                prior,
                in_keys=["state", "belief", "action"],
                out_keys=[("next", "prior_logits"), ("next", "state"), ("next", "belief")],
            ),
            TensorDictModule(
                posterior,
                in_keys=[("next", "belief"), ("next", "encoded")],
                out_keys=[("next", "posterior_logits"), ("next", "state")],
            ),
            reset_key="is_init",
        ),
        TensorDictModule(
            MLP(in_features=12, out_features=3, num_cells=8, depth=1),
            in_keys=features,
            out_keys=[("next", "reco_pixels")],
        ),
        TensorDictModule(
            MLP(in_features=12, out_features=8, depth=0), in_keys=features, out_keys=[("next", "projection")]
        ),
        TensorDictModule(reward, in_keys=features, out_keys=[("next", "reward")]),
    )


def _doc_imagination_env(prior: RSSMPriorV3, reward: nn.Module) -> DreamerEnv:
    env = DreamerEnv(
        WorldModelWrapper(
            TensorDictModule(prior, in_keys=["state", "belief", "action"], out_keys=["_", "state", "belief"]),
            TensorDictModule(reward, in_keys=["state", "belief"], out_keys=["reward"]),
        ),
        prior_shape=(4,),
        belief_shape=(8,),
    )
    env.observation_spec = Composite(state=Unbounded(4), belief=Unbounded(8))
    env.state_spec = env.observation_spec.clone()
    env.action_spec = Bounded(-1, 1, (1,))
    env.reward_spec = Unbounded((1,))
    return env


def doc_learner(model_loss, actor_loss, seed: int = 0):
    """The learner of TorchRL's ``DreamerV3Loss`` docstring example: ``(loss_module, target_updater)``.

    ``model_loss(world_model, **kwargs)`` and ``actor_loss(actor, value, env, **kwargs)``
    build the two losses (TorchRL's classes or a ``with_torchrl_defaults``); the value
    loss is TorchRL's, with a slow critic. The same ``seed`` gives the same parameters.
    """
    torch.manual_seed(seed)
    prior = RSSMPriorV3(
        action_shape=(1,), hidden_dim=8, rnn_hidden_dim=8, num_categoricals=2, num_classes=2, action_dim=1
    )
    posterior = RSSMPosteriorV3(hidden_dim=8, rnn_hidden_dim=8, num_categoricals=2, num_classes=2, obs_embed_dim=8)
    reward = MLP(in_features=12, out_features=1, num_cells=8, depth=1)
    actor = ProbabilisticTensorDictSequential(
        TensorDictModule(
            MLP(in_features=12, out_features=2, num_cells=8, depth=1), in_keys=["state", "belief"], out_keys=["params"]
        ),
        TensorDictModule(NormalParamExtractor(), in_keys=["params"], out_keys=["loc", "scale"]),
        ProbabilisticTensorDictModule(
            in_keys=["loc", "scale"], out_keys=["action"], distribution_class=TanhNormal, return_log_prob=True
        ),
    )
    value = TensorDictModule(
        MLP(in_features=12, out_features=1, num_cells=8, depth=1), in_keys=["state", "belief"], out_keys=["state_value"]
    )
    world = model_loss(_doc_world_model(prior, posterior, reward), reward_two_hot=False, detach_output=False)
    world.set_keys(pixels="observation")
    if "encoded_latents" in type(world).default_keys.__dataclass_fields__:
        world.set_keys(encoded_latents="encoded")
    imagination = actor_loss(actor, value, _doc_imagination_env(prior, reward), imagination_horizon=3)
    critic = DreamerV3ValueLoss(value, actor_loss=imagination, slow_critic_regularization=1.0)
    return DreamerV3Loss(world, imagination, critic), SoftUpdate(critic, tau=0.02)


def doc_sample(seed: int = 1) -> TensorDict:
    """The ``[2, 3]`` replay sample of TorchRL's ``DreamerV3Loss`` docstring example, with random observations."""
    generator = torch.Generator().manual_seed(seed)
    flags = {key: torch.zeros(2, 3, 1, dtype=torch.bool) for key in ("done", "terminated")}
    return TensorDict(
        {
            "state": torch.zeros(2, 3, 4),
            "belief": torch.zeros(2, 3, 8),
            "action": torch.rand(2, 3, 1, generator=generator) * 2 - 1,
            "is_init": torch.tensor([True, False, False]).expand(2, 3).unsqueeze(-1).clone(),
            "next": {
                "observation": torch.randn(2, 3, 3, generator=generator),
                "reward": torch.randn(2, 3, 1, generator=generator),
                **flags,
            },
        },
        [2, 3],
    )
