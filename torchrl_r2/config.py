"""Configuration of the R2-Dreamer learner: paper defaults and model sizes.

Every hyperparameter lives in exactly one field here, with its default; the
settings of one representation method only are a nested dataclass of their own
(``R2DreamerConfig.dreamer_pro``: :class:`DreamerProConfig`). The Hydra recipe of
``examples/`` registers these dataclasses as its schema
(:mod:`torchrl_r2.training.recipe`), so ``model.<field>`` and
``model.dreamer_pro.<field>`` are these names. Sizes are overlays that set widths only.
"""
from __future__ import annotations

import dataclasses
import functools
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field

from torchrl_r2.objectives.weights import WorldModelWeights
from torchrl_r2.registry import REP_LOSSES, get_method
from torchrl_r2.validation import check_fields, check_number

__all__ = [
    "BarlowTwinsConfig",
    "DreamerProConfig",
    "InfoNCEConfig",
    "ModelSize",
    "MODEL_SIZES",
    "R2DreamerConfig",
    "ReconstructionConfig",
    "REP_LOSSES",
    "ENCODERS",
    "OPTIMIZERS",
    "STRAIGHT_THROUGH_ESTIMATORS",
]
#: Image encoders selectable with ``R2DreamerConfig.encoder``.
ENCODERS = ("reference", "torchrl")
#: Straight-through estimators of the latents, ``R2DreamerConfig.straight_through``
#: (``torchrl_r2.modules.distributions.STRAIGHT_THROUGH`` implements them).
STRAIGHT_THROUGH_ESTIMATORS = ("gumbel", "probs")
#: Optimisers selectable with ``R2DreamerConfig.optimizer`` (built by ``torchrl_r2.make_agent``).
OPTIMIZERS = ("laprop", "torchrl")


@dataclass(frozen=True)
class ModelSize:
    """Widths of one model size (the reference's ``configs/model/sizeXX.yaml``).

    Args:
        deter (int): Deterministic state size ``D``.
        hidden (int): Hidden width of the RSSM layers.
        classes (int): Classes ``K`` per categorical.
        stoch (int): Number of categoricals ``S``.
        cnn_depth (int): Base channel count of the CNN encoder/decoder.
        units (int): Width of the MLP heads (reward, continue, actor, critic).
        blocks (int): Blocks of the block GRU.
    """

    deter: int
    hidden: int
    classes: int
    stoch: int = 32
    cnn_depth: int = 16
    units: int = 256
    blocks: int = 8


#: The reference's sizes (r2dreamer-reference.md section 1.1) plus a CPU "tiny".
MODEL_SIZES: dict[str, ModelSize] = {
    "tiny": ModelSize(deter=256, hidden=64, classes=8, stoch=16, cnn_depth=8, units=64),
    "12M": ModelSize(deter=2048, hidden=256, classes=16, cnn_depth=16, units=256),
    "25M": ModelSize(deter=3072, hidden=384, classes=24, cnn_depth=24, units=384),
    "50M": ModelSize(deter=4096, hidden=512, classes=32, cnn_depth=32, units=512),
    "100M": ModelSize(deter=6144, hidden=768, classes=48, cnn_depth=48, units=768),
    "200M": ModelSize(deter=8192, hidden=1024, classes=64, cnn_depth=64, units=1024),
    "400M": ModelSize(deter=12288, hidden=1536, classes=96, cnn_depth=96, units=1536),
}


class _MethodSettings:
    """Base of a method's nested settings: checked on construction and by :meth:`validate`.

    Subclasses (dataclasses) list the fields that must be ``>= 0``, ``> 0`` and ``>= 1``.
    """

    _non_negative: tuple[str, ...] = ()
    _positive: tuple[str, ...] = ()
    _at_least_one: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Types, then ranges; one error naming ``Class.field`` and the value (NaN and inf refused)."""
        check_fields(self)
        rules = ((self._non_negative, 0, False), (self._positive, 0, True), (self._at_least_one, 1, False))
        for names, low, strict in rules:
            for name in names:
                check_number(f"{type(self).__name__}.{name}", getattr(self, name), low=low, strict=strict)


@dataclass
class BarlowTwinsConfig(_MethodSettings):
    """Settings of R2-Dreamer's Barlow Twins term (``rep_loss="r2dreamer"``; Hydra ``model.barlow_twins.*``).

    Args:
        lambda_barlow (float): Barlow Twins weight ``beta_BT``. Defaults to ``0.05``.
        redundancy_weight (float): Barlow Twins ``alpha``. Defaults to ``5e-4``.
        eps (float): Standardisation epsilon. Defaults to ``1e-5``.

    Examples:
        >>> from torchrl_r2.config import BarlowTwinsConfig
        >>> BarlowTwinsConfig(lambda_barlow=-1.0)
        Traceback (most recent call last):
        ...
        ValueError: BarlowTwinsConfig.lambda_barlow must be >= 0, got -1.0.
    """

    lambda_barlow: float = 0.05
    redundancy_weight: float = 5e-4
    eps: float = 1e-5

    _non_negative = ("lambda_barlow", "redundancy_weight")
    _positive = ("eps",)


@dataclass
class ReconstructionConfig(_MethodSettings):
    """Settings of Dreamer's decoder term (``rep_loss="dreamer"``; Hydra ``model.reconstruction.*``).

    Args:
        lambda_reconstruction (float): Decoder weight. Defaults to ``1.0``.

    Examples:
        >>> from torchrl_r2.config import ReconstructionConfig
        >>> ReconstructionConfig().lambda_reconstruction
        1.0
    """

    lambda_reconstruction: float = 1.0

    _non_negative = ("lambda_reconstruction",)


@dataclass
class InfoNCEConfig(_MethodSettings):
    """Settings of the InfoNCE term (``rep_loss="infonce"``; Hydra ``model.infonce.*``).

    Args:
        lambda_infonce (float): InfoNCE weight. Defaults to ``1.0``.

    Examples:
        >>> from torchrl_r2.config import InfoNCEConfig
        >>> InfoNCEConfig(lambda_infonce=float("nan"))
        Traceback (most recent call last):
        ...
        ValueError: InfoNCEConfig.lambda_infonce must be finite, got nan.
    """

    lambda_infonce: float = 1.0

    _non_negative = ("lambda_infonce",)


@dataclass
class DreamerProConfig(_MethodSettings):
    """Settings of DreamerPro (``rep_loss="dreamerpro"``; Hydra ``model.dreamer_pro.*``).

    Args:
        lambda_swav (float): The SwAV term between two augmented views.
            Defaults to ``1.0``.
        lambda_temporal (float): The temporal term (latent state predicts the
            prototype assignment of its frame). Defaults to ``1.0``.
        lambda_norm (float): The penalty on projection norms away from 1.
            Defaults to ``1.0``.
        num_prototypes (int): Prototypes ``P``. Defaults to ``2500``.
        prototype_dim (int): Size of the prototype space. Defaults to ``32``.
        temperature (float): Softmax temperature of the prototype scores.
            Defaults to ``0.1``.
        sinkhorn_eps (float): Entropic regularisation of Sinkhorn-Knopp.
            Defaults to ``0.05``.
        sinkhorn_iterations (int): Sinkhorn-Knopp rounds. Defaults to ``3``.
        freeze_prototypes_updates (int): Updates during which the prototypes get
            no gradient. Defaults to ``10_000``.
        target_encoder_tau (float): EMA fraction of the target encoder and
            projection per update, in ``(0, 1]``. Defaults to ``0.05``.
        shift (int): Maximum random shift (pixels) of the augmented views, one
            shift per sequence. Defaults to ``3``.
        warm_up (int): First steps of each sequence left out of the SwAV and
            temporal terms. Defaults to ``1``.

    Examples:
        >>> from torchrl_r2.config import DreamerProConfig
        >>> DreamerProConfig(num_prototypes=64).num_prototypes
        64
        >>> DreamerProConfig(target_encoder_tau=0.0)
        Traceback (most recent call last):
        ...
        ValueError: DreamerProConfig.target_encoder_tau must be in (0, 1], got 0.0.
    """

    lambda_swav: float = 1.0
    lambda_temporal: float = 1.0
    lambda_norm: float = 1.0
    num_prototypes: int = 2500
    prototype_dim: int = 32
    temperature: float = 0.1
    sinkhorn_eps: float = 0.05
    sinkhorn_iterations: int = 3
    freeze_prototypes_updates: int = 10_000
    target_encoder_tau: float = 0.05
    shift: int = 3
    warm_up: int = 1

    _non_negative = (
        "lambda_swav", "lambda_temporal", "lambda_norm", "freeze_prototypes_updates", "shift", "warm_up"
    )
    _positive = ("temperature", "sinkhorn_eps")
    _at_least_one = ("num_prototypes", "prototype_dim", "sinkhorn_iterations")

    def validate(self) -> None:
        super().validate()
        if not 0 < self.target_encoder_tau <= 1:
            raise ValueError(
                f"DreamerProConfig.target_encoder_tau must be in (0, 1], got {self.target_encoder_tau}."
            )


@dataclass
class R2DreamerConfig:
    """All learner hyperparameters, with the paper's values as defaults.

    Args:
        size (str): A key of :data:`MODEL_SIZES`. Defaults to ``"12M"``.
        rep_loss (str): Representation objective, one of :data:`REP_LOSSES`:
            ``"r2dreamer"`` (Barlow Twins), ``"dreamer"`` (a decoder:
            ``ReconstructionWorldModelLoss``), ``"infonce"`` (contrastive,
            Dreamer-InfoNCE), ``"dreamerpro"`` (SwAV prototypes with augmentation,
            pixels only) or ``"none"`` (no representation loss: the paper's "Dreamer
            without decoder"). Defaults to ``"r2dreamer"``.
        encoder (str): ``"reference"`` (stride-1 convs + max-pooling, as the
            authors) or ``"torchrl"`` (TorchRL's ``DreamerV3ImageEncoder``, stride-2 convs, run on
            ``channels_last`` maps: ``StrideTwoImageEncoder``).
            Pixel observations only. Defaults to ``"reference"``.
        cnn_mults (tuple[int, ...]): Channel multipliers. Defaults to ``(2, 3, 4, 4)``.
        cnn_kernel (int): Convolution kernel size. Defaults to ``5``.
        mlp_layers (int): Hidden layers of the proprio encoder/decoder, actor and
            critic. Defaults to ``3``.
        head_layers (int): Hidden layers of the reward and continue heads.
            Defaults to ``1``.
        unimix (float): Uniform mixture of the latent categoricals when they are
            sampled (posterior rollout, imagination, acting). Defaults to ``0.01``.
        straight_through (str): Gradient estimator of the sampled latents, one of
            :data:`STRAIGHT_THROUGH_ESTIMATORS`: ``"gumbel"`` (the authors' code:
            Gumbel-softmax hard sample, tau 1, of the unimix distribution; gradient
            of ``softmax(log p + g)``) or ``"probs"`` (DreamerV3 and TorchRL: a
            sample of ``p`` with the gradient of ``p``). Defaults to ``"gumbel"``.
        kl_unimix (float): Uniform mixture of the categoricals inside the dynamics
            and representation KL. Defaults to ``0.0`` (the authors' code: KL of the
            raw logits); ``0.01`` is DreamerV3's and TorchRL's KL of the unimix
            distributions.
        lambda_reward (float): Reward NLL weight. Defaults to ``1.0``.
        lambda_continue (float): Continue NLL weight. Defaults to ``1.0``.
        lambda_dynamic (float): ``beta_dyn``. Defaults to ``1.0``.
        lambda_representation (float): ``beta_rep``. Defaults to ``0.1``.
        free_bits (float): Lower clip of each KL summed over the categoricals.
            Defaults to ``1.0``.
        barlow_twins (BarlowTwinsConfig): ``"r2dreamer"``'s settings
            (``lambda_barlow`` 0.05, ``redundancy_weight`` 5e-4, ``eps`` 1e-5).
        reconstruction (ReconstructionConfig): ``"dreamer"``'s
            (``lambda_reconstruction`` 1.0).
        infonce (InfoNCEConfig): ``"infonce"``'s (``lambda_infonce`` 1.0).
        dreamer_pro (DreamerProConfig): ``"dreamerpro"``'s (prototypes, Sinkhorn,
            EMA target, shift: see :class:`DreamerProConfig`).
        imagination_horizon (int): Imagined steps. Defaults to ``15``.
        discount_horizon (float): ``gamma = 1 - 1 / discount_horizon``.
            Defaults to ``333``.
        lmbda (float): lambda-return coefficient. Defaults to ``0.95``.
        discount_first_step (bool): Weight the first imagined state's loss terms by
            ``gamma * c_0`` (the authors' ``w_k = prod_{j<=k} gamma * c_j``);
            ``False`` gives TorchRL's ``w_0 = c_0``. Defaults to ``True``.
        actor_entropy (float): Entropy bonus ``eta``. Defaults to ``3e-4``.
        actor_min_std (float): Defaults to ``0.1``.
        actor_max_std (float): Defaults to ``1.0``.
        actor_unimix (float): Uniform mixture of the one-hot actor's categorical
            (discrete actions; :class:`~torchrl_r2.modules.DreamerV3OneHotActor`).
            Defaults to ``0.01``.
        return_norm_rate (float): EMA rate of the 5-95% return range (decay
            ``1 - rate`` = 0.99). Defaults to ``0.01``.
        slow_critic_regularization (float): Weight of the slow-critic target.
            Defaults to ``1.0``.
        slow_critic_tau (float): EMA fraction of the slow critic. Defaults to ``0.02``.
        replay_value_weight (float): Replay critic loss weight. Defaults to ``0.3``.
        optimizer (str): One of :data:`OPTIMIZERS`: ``"laprop"`` (the authors':
            :class:`~torchrl_r2.optim.LaProp`, AGC and warm-up ``lr * min(1, k / W)``
            at update ``k = 1, 2, ...``) or ``"torchrl"`` (TorchRL's
            ``DreamerV3Optimizer``, whose warm-up starts at zero). Defaults to ``"laprop"``.
        lr (float): Learning rate (all modules). Defaults to ``4e-5``.
        adam_eps (float): Defaults to ``1e-20``.
        beta1 (float): Defaults to ``0.9``.
        beta2 (float): Defaults to ``0.999``.
        agc (float): Adaptive gradient clipping ratio. Defaults to ``0.3``.
        warmup_updates (int): Linear learning-rate warm-up. Defaults to ``1000``.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig
        >>> cfg = R2DreamerConfig(size="tiny", rep_loss="dreamer")
        >>> cfg.model.deter, cfg.gamma
        (256, 0.996996996996997)
    """

    size: str = "12M"
    rep_loss: str = "r2dreamer"
    encoder: str = "reference"
    cnn_mults: tuple[int, ...] = (2, 3, 4, 4)
    cnn_kernel: int = 5
    mlp_layers: int = 3
    head_layers: int = 1
    unimix: float = 0.01
    straight_through: str = "gumbel"
    kl_unimix: float = WorldModelWeights.unimix
    # The terms every method shares; their defaults are those of the losses' WorldModelWeights.
    lambda_reward: float = WorldModelWeights.lambda_reward
    lambda_continue: float = WorldModelWeights.lambda_continue
    lambda_dynamic: float = WorldModelWeights.lambda_dynamic
    lambda_representation: float = WorldModelWeights.lambda_representation
    free_bits: float = WorldModelWeights.free_bits
    # One method's settings each (registry entry ``settings``).
    barlow_twins: BarlowTwinsConfig = field(default_factory=BarlowTwinsConfig)
    reconstruction: ReconstructionConfig = field(default_factory=ReconstructionConfig)
    infonce: InfoNCEConfig = field(default_factory=InfoNCEConfig)
    dreamer_pro: DreamerProConfig = field(default_factory=DreamerProConfig)
    imagination_horizon: int = 15
    discount_horizon: float = 333.0
    lmbda: float = 0.95
    discount_first_step: bool = True
    actor_entropy: float = 3e-4
    actor_min_std: float = 0.1
    actor_max_std: float = 1.0
    actor_unimix: float = 0.01
    return_norm_rate: float = 0.01
    slow_critic_regularization: float = 1.0
    slow_critic_tau: float = 0.02
    replay_value_weight: float = 0.3
    optimizer: str = "laprop"
    lr: float = 4e-5
    adam_eps: float = 1e-20
    beta1: float = 0.9
    beta2: float = 0.999
    agc: float = 0.3
    warmup_updates: int = 1000

    def __post_init__(self) -> None:
        self.cnn_mults = tuple(self.cnn_mults)
        for name, settings_class in _settings_fields(type(self)).items():
            value = getattr(self, name)
            if isinstance(value, Mapping):  # from a saved config or a Hydra dict
                owner = f"{type(self).__name__}.{name}"
                setattr(self, name, _settings_from_mapping(settings_class, value, owner))
        self.validate()

    def validate(self) -> None:
        """Check every field; raise one error naming the field, the allowed values and the value.

        Types first (``TypeError``: an ``int`` field given ``2.5``, a number given
        ``"1e-4"``, a nested settings field given something else), then ranges
        (``ValueError``; NaN and inf are refused everywhere). ``rep_loss`` must be
        registered (:data:`REP_LOSSES`), and the method's settings field must exist.
        """
        check_fields(self)
        for name, settings_class in _settings_fields(type(self)).items():
            value = getattr(self, name)
            if not isinstance(value, settings_class):
                raise TypeError(
                    f"{type(self).__name__}.{name} must hold a {settings_class.__name__} (or a dict of its "
                    f"fields), got {value!r}."
                )
            value.validate()
        if self.size not in MODEL_SIZES:
            raise ValueError(f"size={self.size!r} is unknown; choose one of {sorted(MODEL_SIZES)}.")
        method = get_method(self.rep_loss)
        if method.settings is not None and method.settings not in _settings_fields(type(self)):
            raise ValueError(
                f"rep_loss={self.rep_loss!r} reads its settings from {type(self).__name__}."
                f"{method.settings}, which is not a field; add it (a dataclass with defaults) to the config class."
            )
        for name, allowed in (
            ("encoder", ENCODERS),
            ("straight_through", STRAIGHT_THROUGH_ESTIMATORS),
            ("optimizer", OPTIMIZERS),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}={getattr(self, name)!r} is unknown; choose one of {allowed}.")
        for name in (
            "lambda_reward", "lambda_continue", "lambda_dynamic", "lambda_representation", "free_bits",
            "actor_entropy", "slow_critic_regularization", "replay_value_weight", "agc", "warmup_updates",
            "head_layers",
        ):
            check_number(name, getattr(self, name), low=0)
        for name in ("lr", "adam_eps", "return_norm_rate"):
            check_number(name, getattr(self, name), low=0, strict=True)
        for name in ("imagination_horizon", "mlp_layers", "cnn_kernel"):
            check_number(name, getattr(self, name), low=1)
        check_number("discount_horizon", self.discount_horizon, low=1, strict=True)
        for name in ("lmbda", "beta1", "beta2", "unimix", "kl_unimix", "actor_unimix", "slow_critic_tau"):
            if not 0 <= getattr(self, name) < 1:
                raise ValueError(f"{name} must be in [0, 1), got {getattr(self, name)}.")
        if not 0 < self.actor_min_std < self.actor_max_std:
            raise ValueError(
                "need 0 < actor_min_std < actor_max_std, got "
                f"{self.actor_min_std} and {self.actor_max_std}."
            )

    @property
    def world_model_weights(self) -> WorldModelWeights:
        """The shared world-model weights (``lambda_*``, ``free_bits``, ``kl_unimix``) for the loss."""
        return WorldModelWeights(
            lambda_reward=self.lambda_reward,
            lambda_continue=self.lambda_continue,
            lambda_dynamic=self.lambda_dynamic,
            lambda_representation=self.lambda_representation,
            free_bits=self.free_bits,
            unimix=self.kl_unimix,
        )

    @property
    def model(self) -> ModelSize:
        """The :class:`ModelSize` named by :attr:`size`."""
        return MODEL_SIZES[self.size]

    @property
    def gamma(self) -> float:
        """Discount ``1 - 1 / discount_horizon``."""
        return 1 - 1 / self.discount_horizon

    def replace(self, **changes) -> R2DreamerConfig:
        """Return a validated copy with ``changes`` applied."""
        return dataclasses.replace(self, **changes)


@functools.cache
def _settings_fields(config_class: type) -> dict[str, type]:
    """The fields of ``config_class`` that hold a method's nested settings: name -> dataclass."""
    hints = typing.get_type_hints(config_class)
    return {
        f.name: hints[f.name]
        for f in dataclasses.fields(config_class)
        if isinstance(hints[f.name], type) and issubclass(hints[f.name], _MethodSettings)
    }


def _settings_from_mapping(settings_class: type, values: Mapping, owner: str):
    names = [f.name for f in dataclasses.fields(settings_class)]
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise TypeError(f"{owner} has no field {unknown[0]!r}; its fields are {names}.")
    return settings_class(**values)
