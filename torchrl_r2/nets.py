"""Build every network of the learner from its config and wire them into TensorDict modules.

:class:`DreamerNets` owns the parameters (encoder, RSSM prior and posterior, the
method's own networks: a projector, a decoder or prototype heads; reward and continue
heads, actor, critic). It reads the config once, here, above the layers of networks
(:mod:`torchrl_r2.modules`) and methods (:mod:`torchrl_r2.methods`). Its methods
return the TensorDict views that TorchRL's DreamerV3 classes consume; every view
shares the same parameters, so one optimiser over :class:`DreamerNets` (or over
the loss module) trains all of them.

The RSSM is TorchRL's with our straight-through estimator
(:mod:`torchrl_r2.modules.rssm`, ``config.straight_through``): the training
rollout, imagination and acting all sample through the same two modules.

Key wiring (TorchRL's, so the rollout takes its tensor fast path):
a ``[B, T]`` sample has ``state``, ``belief``, ``action``, ``is_init`` at the
root and the observation under ``"next"``; the world model writes
``("next", k)`` for ``k`` in ``encoded_latents``, ``prior_logits``,
``posterior_logits``, ``state``, ``belief``, ``projection`` (or ``reco_pixels``),
``reward_logits`` and ``continue_pred``.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Composite, TensorSpec, Unbounded
from torchrl.envs.model_based import DreamerEnv
from torchrl.modules import (
    DreamerV3MLP,
    RSSMStateEstimatorV3,
    SymExpTwoHot,
    WorldModelWrapper,
)

from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.methods import NetworkSizes, RepresentationMethod, get_method
from torchrl_r2.modules.action_space import ActionSpace
from torchrl_r2.modules.actor import DreamerV3ContinuousActor, DreamerV3OneHotActor
from torchrl_r2.modules.encoder import ReferenceImageEncoder
from torchrl_r2.modules.proprio_encoder import ProprioEncoder
from torchrl_r2.modules.rms_norm import use_fast_rms_norm
from torchrl_r2.modules.rssm import R2RSSMPosterior, R2RSSMPrior, R2RSSMRollout
from torchrl_r2.modules.stride_encoder import StrideTwoImageEncoder

__all__ = ["DreamerNets", "make_world_model"]

_NEXT_FEATURES = [("next", "state"), ("next", "belief")]
_FEATURES = ["state", "belief"]
#: The networks every method shares (a method's own network takes another name).
_SHARED_NETWORKS = ("encoder", "prior", "posterior", "reward", "cont", "actor", "value", "two_hot")


class _Carry(nn.Module):
    """Identity on several tensors: copies acting state to ``"next"`` for the collector."""

    def forward(self, *values: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return values


class DreamerNets(nn.Module):
    """All trainable networks of R2-Dreamer (or a baseline) for one environment.

    Args:
        config (R2DreamerConfig): Sizes and options (``method`` names the registered
            method whose networks are built: the projector, the decoder, the prototype
            heads or none; ``encoder`` picks the CNN).
        action_dim (int, optional): Size ``A`` of a continuous action, in ``[-1, 1]``.
        observation_shape (tuple[int, ...], optional): ``(C, H, W)`` uint8 pixels
            (read from ``"pixels"``) or ``(O,)`` float vectors (read from
            ``"observation"``). Defaults to ``(3, 64, 64)``.

    Keyword Args:
        action_spec (TensorSpec, optional): The env's action spec, in place of
            ``action_dim``; it picks the actor (:class:`~torchrl_r2.modules.ActionSpace`):
            ``Bounded`` the continuous one, ``OneHot`` / ``Categorical`` /
            ``MultiOneHot`` / ``MultiCategorical`` the one-hot one. Give exactly one
            of the two.

    Attributes:
        encoder, prior, posterior, reward, cont, actor, value: the networks
        (``prior`` / ``posterior``: :class:`~torchrl_r2.modules.rssm.R2RSSMPrior` /
        :class:`~torchrl_r2.modules.rssm.R2RSSMPosterior`, TorchRL's V3 modules
        sampling with ``config.straight_through``; ``actor``:
        :class:`~torchrl_r2.modules.DreamerV3ContinuousActor` or
        :class:`~torchrl_r2.modules.DreamerV3OneHotActor`);
        projector (``"r2dreamer"``, ``"infonce"``), decoder (``"dreamer"``) and
        prototype_heads (``"dreamerpro"``) are ``None`` when the method has no
        use for them; a registered method's other networks are attributes by their name.
        method (RepresentationMethod): The registry entry of ``config.method``.
        action_space (ActionSpace): The kind and sizes of the actions.
        observation_key (str): ``"pixels"`` or ``"observation"``.
        sizes (NetworkSizes): The shared networks' sizes, which the method's networks are built to.
        action_dim, state_dim, belief_dim, embed_dim (int): ``A``, ``S*K``, ``D``, ``E``.

    Examples:
        >>> from torchrl_r2 import DreamerNets, R2DreamerConfig
        >>> nets = DreamerNets(R2DreamerConfig(size="tiny"), action_dim=2)
        >>> nets.state_dim, nets.belief_dim, nets.embed_dim
        (128, 256, 512)
        >>> sorted(nets.parameter_counts())[:3]
        ['actor', 'cont', 'encoder']
        >>> from torchrl.data import OneHot
        >>> type(DreamerNets(R2DreamerConfig(size="tiny"), action_spec=OneHot(5)).actor).__name__
        'DreamerV3OneHotActor'
    """

    def __init__(
        self,
        config: R2DreamerConfig,
        action_dim: int | None = None,
        observation_shape: tuple[int, ...] = (3, 64, 64),
        *,
        action_spec: TensorSpec | None = None,
    ):
        super().__init__()
        observation_shape = tuple(observation_shape)
        if len(observation_shape) not in (1, 3):
            raise ValueError(
                f"observation_shape must be (C, H, W) for pixels or (O,) for vectors; got {observation_shape}."
            )
        self.config = config
        self.method: RepresentationMethod = get_method(config.method.name)
        self.action_space = ActionSpace.resolve(action_dim, action_spec)
        self.action_dim = self.action_space.dim
        self.observation_shape = observation_shape
        self.from_pixels = len(observation_shape) == 3
        self.observation_key = "pixels" if self.from_pixels else "observation"
        size = config.model
        self.state_dim = size.stoch * size.classes
        self.belief_dim = size.deter
        # The build order is the parameters' draw order from the global RNG.
        self.encoder = self._make_encoder()
        self.embed_dim = self.encoder.output_features(*((observation_shape,) if self.from_pixels else ()))
        self.prior, self.posterior = self._make_rssm()
        self.sizes = NetworkSizes(
            self.state_dim,
            self.belief_dim,
            self.embed_dim,
            observation_shape,
            size.units,
            config.mlp_layers,
            size.cnn_depth,
            config.cnn_mults,
            config.cnn_kernel,
            size.blocks,
        )
        self._make_method_networks()
        features = self.sizes.feature_dim
        self.reward = DreamerV3MLP(features, 255, depth=config.head_layers, num_cells=size.units, outscale=0.0)
        self.cont = DreamerV3MLP(features, 1, depth=config.head_layers, num_cells=size.units, outscale=1.0)
        self.actor = self._make_actor(features)
        self.value = DreamerV3MLP(features, 255, depth=config.mlp_layers, num_cells=size.units, outscale=0.0)
        self.two_hot = SymExpTwoHot(255)
        # TorchRL's norm modules -> ours (same weights; fewer passes on CPU, F.rms_norm elsewhere)
        use_fast_rms_norm(self)

    def _make_encoder(self) -> nn.Module:
        config, size = self.config, self.config.model
        if not self.from_pixels:
            return ProprioEncoder(self.observation_shape[0], units=size.units, depth=config.mlp_layers)
        encoder_class = {"reference": ReferenceImageEncoder, "torchrl": StrideTwoImageEncoder}[config.encoder]
        return encoder_class(
            in_channels=self.observation_shape[0],
            depth=size.cnn_depth,
            mults=config.cnn_mults,
            kernel_size=config.cnn_kernel,
        )

    def _make_rssm(self) -> tuple[R2RSSMPrior, R2RSSMPosterior]:
        config, size = self.config, self.config.model
        sampling = {"unimix": config.unimix, "straight_through": config.straight_through}
        prior = R2RSSMPrior(
            action_shape=(self.action_dim,),
            action_dim=self.action_dim,
            hidden_dim=size.hidden,
            rnn_hidden_dim=size.deter,
            num_categoricals=size.stoch,
            num_classes=size.classes,
            recurrent_model="block_gru",
            num_blocks=size.blocks,
            num_layers=1,
            prior_num_layers=2,
            **sampling,
        )
        posterior = R2RSSMPosterior(
            hidden_dim=size.hidden,
            num_categoricals=size.stoch,
            num_classes=size.classes,
            rnn_hidden_dim=size.deter,
            obs_embed_dim=self.embed_dim,
            use_rms_norm=True,
            num_layers=1,
            **sampling,
        )
        return prior, posterior

    def _make_method_networks(self) -> None:
        """The method's own networks (its entry's ``networks``), each an attribute by its name."""
        self.projector = self.decoder = self.prototype_heads = None
        for network in self.method.networks:
            if network.name in _SHARED_NETWORKS or getattr(self, network.name, None) is not None:
                raise ValueError(
                    f"model.method={self.method.name!r} has a network named {network.name!r}, which DreamerNets "
                    "uses itself."
                )
            setattr(self, network.name, network.build(self.sizes, self.config.method))

    def _make_actor(self, feature_dim: int) -> nn.Module:
        config, units, space = self.config, self.config.model.units, self.action_space
        if space.discrete:
            sizes = space.sizes[0] if len(space.sizes) == 1 else space.sizes
            return DreamerV3OneHotActor(
                feature_dim, sizes, depth=config.mlp_layers, num_cells=units, unimix=config.actor_unimix
            )
        return DreamerV3ContinuousActor(
            feature_dim,
            space.dim,
            depth=config.mlp_layers,
            num_cells=units,
            min_std=config.actor_min_std,
            max_std=config.actor_max_std,
        )

    def parameter_counts(self) -> dict[str, int]:
        """Trainable parameters per network (``None`` networks are left out)."""
        return {
            name: sum(p.numel() for p in module.parameters())
            for name, module in self.named_children()
            if module is not None and any(True for _ in module.parameters())
        }

    def _reward_and_continue(self, features: list) -> list[TensorDictModule]:
        return [
            TensorDictModule(self.reward, in_keys=features, out_keys=[("next", "reward_logits")]),
            TensorDictModule(self.cont, in_keys=features, out_keys=[("next", "continue_pred")]),
        ]

    def world_model(self) -> TensorDictSequential:
        """``[B, T]`` sample -> encoder, RSSM posterior rollout, the method's networks, reward and continue."""
        obs = ("next", self.observation_key)
        modules = [
            TensorDictModule(self.encoder, in_keys=[obs], out_keys=[("next", "encoded_latents")]),
            R2RSSMRollout(
                TensorDictModule(
                    self.prior,
                    in_keys=["state", "belief", "action"],
                    out_keys=[("next", "prior_logits"), ("next", "state"), ("next", "belief")],
                ),
                TensorDictModule(
                    self.posterior,
                    in_keys=[("next", "belief"), ("next", "encoded_latents")],
                    out_keys=[("next", "posterior_logits"), ("next", "state")],
                ),
                reset_key="is_init",
            ),
        ]
        for network in self.method.networks:
            if network.out_key is not None:
                module = getattr(self, network.name)
                modules.append(TensorDictModule(module, in_keys=_NEXT_FEATURES, out_keys=[network.out_key]))
        return TensorDictSequential(*modules, *self._reward_and_continue(_NEXT_FEATURES))

    def value_model(self) -> TensorDictSequential:
        """``[state, belief]`` -> ``state_value_logits`` (255 bins) and decoded ``state_value``."""
        return TensorDictSequential(
            TensorDictModule(self.value, in_keys=_FEATURES, out_keys=["state_value_logits"]),
            TensorDictModule(self.two_hot, in_keys=["state_value_logits"], out_keys=["state_value"]),
        )

    def continuation_model(self) -> TensorDictSequential:
        """``[state, belief]`` -> ``continuation`` probability (imagination)."""
        return TensorDictSequential(
            TensorDictModule(self.cont, in_keys=_FEATURES, out_keys=["continue_logits"]),
            TensorDictModule(torch.sigmoid, in_keys=["continue_logits"], out_keys=["continuation"]),
        )

    def imagination_env(self) -> DreamerEnv:
        """A :class:`~torchrl.envs.model_based.DreamerEnv` stepping the RSSM prior."""
        transition = TensorDictModule(
            self.prior, in_keys=["state", "belief", "action"], out_keys=["prior_logits", "state", "belief"]
        )
        reward = TensorDictSequential(
            TensorDictModule(self.reward, in_keys=_FEATURES, out_keys=["reward_logits"]),
            TensorDictModule(self.two_hot, in_keys=["reward_logits"], out_keys=["reward"]),
        )
        env = DreamerEnv(
            WorldModelWrapper(transition, reward),
            prior_shape=torch.Size([self.state_dim]),
            belief_shape=torch.Size([self.belief_dim]),
        )
        env.observation_spec = Composite(state=Unbounded(self.state_dim), belief=Unbounded(self.belief_dim))
        env.state_spec = env.observation_spec.clone()
        env.action_spec = self.action_space.spec()
        env.reward_spec = Unbounded((1,))
        return env

    def acting_policy(self) -> TensorDictSequential:
        """Recurrent acting policy for a TorchRL ``Collector``.

        Reads ``pixels`` (or ``observation``), ``state``, ``belief``,
        ``previous_action`` and ``is_init``; writes the posterior ``state`` and
        ``belief``, ``action`` (sampled under ``ExplorationType.RANDOM``, the mode
        under ``DETERMINISTIC``: ``tanh(mu)``, or the one-hot of the most likely
        action) and ``("next", state / belief /
        previous_action)`` for the next step. The env needs a primer for the three
        recurrent entries and an ``InitTracker``.
        """
        return TensorDictSequential(
            TensorDictModule(self.encoder, in_keys=[self.observation_key], out_keys=["encoded_latents"]),
            RSSMStateEstimatorV3(self.prior, self.posterior),
            self.actor,
            TensorDictModule(
                _Carry(),
                in_keys=["state", "belief", "action"],
                out_keys=[("next", "state"), ("next", "belief"), ("next", "previous_action")],
            ),
        )


def make_world_model(
    config: R2DreamerConfig,
    action_dim: int | None = None,
    observation_shape: tuple[int, ...] = (3, 64, 64),
    *,
    action_spec: TensorSpec | None = None,
) -> TensorDictSequential:
    """Build fresh networks and return their world-model view.

    Args:
        config (R2DreamerConfig): Sizes and options.
        action_dim (int, optional): Continuous action size ``A``.
        observation_shape (tuple[int, ...], optional): ``(C, H, W)`` or ``(O,)``.
            Defaults to ``(3, 64, 64)``.
        action_spec (TensorSpec, optional): The env's action spec, in place of
            ``action_dim`` (see :class:`DreamerNets`).

    Returns:
        The ``TensorDictSequential`` of :meth:`DreamerNets.world_model`.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_world_model
        >>> world_model = make_world_model(R2DreamerConfig(size="tiny"), action_dim=2)
        >>> sorted(map(str, world_model.in_keys))  # plus the rollout's reset key "is_init"
        ["('next', 'pixels')", 'action', 'belief', 'state']
    """
    return DreamerNets(config, action_dim, observation_shape, action_spec=action_spec).world_model()
