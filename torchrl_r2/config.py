"""Configuration of the R2-Dreamer learner: paper defaults and model sizes.

Every hyperparameter lives in exactly one field here; the Hydra YAML of
``examples/`` uses the same names. Sizes are overlays that set widths only.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from torchrl_r2.validation import check_fields, check_number

__all__ = [
    "ModelSize",
    "MODEL_SIZES",
    "R2DreamerConfig",
    "REP_LOSSES",
    "ENCODERS",
    "OPTIMIZERS",
    "STRAIGHT_THROUGH_ESTIMATORS",
]

#: Representation objectives selectable with ``R2DreamerConfig.rep_loss``.
REP_LOSSES = ("r2dreamer", "dreamer", "infonce", "dreamerpro", "none")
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
            authors) or ``"torchrl"`` (``DreamerV3ImageEncoder``, stride-2 convs).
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
        lambda_barlow (float): Barlow Twins weight ``beta_BT``. Defaults to ``0.05``.
        redundancy_weight (float): Barlow Twins ``alpha``. Defaults to ``5e-4``.
        barlow_eps (float): Barlow Twins standardisation epsilon. Defaults to ``1e-5``.
        lambda_reconstruction (float): Decoder weight (``"dreamer"``). Defaults to ``1.0``.
        lambda_infonce (float): InfoNCE weight (``"infonce"``). Defaults to ``1.0``.
        lambda_swav (float): DreamerPro's SwAV term between two augmented views.
            Defaults to ``1.0``.
        lambda_temporal (float): DreamerPro's temporal term (latent state predicts
            the prototype assignment of its frame). Defaults to ``1.0``.
        lambda_norm (float): DreamerPro's penalty on projection norms away from 1.
            Defaults to ``1.0``.
        num_prototypes (int): DreamerPro prototypes ``P``. Defaults to ``2500``.
        prototype_dim (int): Size of the prototype space. Defaults to ``32``.
        prototype_temperature (float): Softmax temperature of the prototype
            scores. Defaults to ``0.1``.
        sinkhorn_eps (float): Entropic regularisation of Sinkhorn-Knopp.
            Defaults to ``0.05``.
        sinkhorn_iterations (int): Sinkhorn-Knopp rounds. Defaults to ``3``.
        freeze_prototypes_updates (int): Updates during which the prototypes get
            no gradient. Defaults to ``10_000``.
        target_encoder_tau (float): EMA fraction of DreamerPro's target encoder and
            projection per update. Defaults to ``0.05``.
        dreamer_pro_shift (int): Maximum random shift (pixels) of DreamerPro's
            augmented views, one shift per sequence. Defaults to ``3``.
        prototype_warm_up (int): First steps of each sequence left out of the
            SwAV and temporal terms. Defaults to ``1``.
        lambda_reward (float): Defaults to ``1.0``.
        lambda_continue (float): Defaults to ``1.0``.
        lambda_dynamic (float): ``beta_dyn``. Defaults to ``1.0``.
        lambda_representation (float): ``beta_rep``. Defaults to ``0.1``.
        free_bits (float): Defaults to ``1.0``.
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
    kl_unimix: float = 0.0
    lambda_barlow: float = 0.05
    redundancy_weight: float = 5e-4
    barlow_eps: float = 1e-5
    lambda_reconstruction: float = 1.0
    lambda_infonce: float = 1.0
    lambda_swav: float = 1.0
    lambda_temporal: float = 1.0
    lambda_norm: float = 1.0
    num_prototypes: int = 2500
    prototype_dim: int = 32
    prototype_temperature: float = 0.1
    sinkhorn_eps: float = 0.05
    sinkhorn_iterations: int = 3
    freeze_prototypes_updates: int = 10_000
    target_encoder_tau: float = 0.05
    dreamer_pro_shift: int = 3
    prototype_warm_up: int = 1
    lambda_reward: float = 1.0
    lambda_continue: float = 1.0
    lambda_dynamic: float = 1.0
    lambda_representation: float = 0.1
    free_bits: float = 1.0
    imagination_horizon: int = 15
    discount_horizon: float = 333.0
    lmbda: float = 0.95
    discount_first_step: bool = True
    actor_entropy: float = 3e-4
    actor_min_std: float = 0.1
    actor_max_std: float = 1.0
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
        self.validate()

    def validate(self) -> None:
        """Check every field; raise one error naming the field, the allowed values and the value.

        Types first (``TypeError``: an ``int`` field given ``2.5``, a number given
        ``"1e-4"``), then ranges (``ValueError``; NaN and inf are refused everywhere).
        """
        check_fields(self)
        if self.size not in MODEL_SIZES:
            raise ValueError(f"size={self.size!r} is unknown; choose one of {sorted(MODEL_SIZES)}.")
        if self.rep_loss not in REP_LOSSES:
            raise ValueError(f"rep_loss={self.rep_loss!r} is unknown; choose one of {REP_LOSSES}.")
        for name, allowed in (
            ("encoder", ENCODERS),
            ("straight_through", STRAIGHT_THROUGH_ESTIMATORS),
            ("optimizer", OPTIMIZERS),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}={getattr(self, name)!r} is unknown; choose one of {allowed}.")
        for name in (
            "lambda_barlow", "redundancy_weight", "lambda_reconstruction", "lambda_reward",
            "lambda_continue", "lambda_dynamic", "lambda_representation", "free_bits",
            "actor_entropy", "slow_critic_regularization", "replay_value_weight", "agc",
            "warmup_updates", "head_layers", "lambda_infonce", "lambda_swav", "lambda_temporal",
            "lambda_norm", "freeze_prototypes_updates", "dreamer_pro_shift", "prototype_warm_up",
        ):
            check_number(name, getattr(self, name), low=0)
        for name in (
            "barlow_eps", "lr", "adam_eps", "return_norm_rate", "prototype_temperature", "sinkhorn_eps",
        ):
            check_number(name, getattr(self, name), low=0, strict=True)
        for name in (
            "imagination_horizon", "mlp_layers", "cnn_kernel", "num_prototypes", "prototype_dim",
            "sinkhorn_iterations",
        ):
            check_number(name, getattr(self, name), low=1)
        check_number("discount_horizon", self.discount_horizon, low=1, strict=True)
        for name in ("lmbda", "beta1", "beta2", "unimix", "kl_unimix", "slow_critic_tau"):
            if not 0 <= getattr(self, name) < 1:
                raise ValueError(f"{name} must be in [0, 1), got {getattr(self, name)}.")
        if not 0 < self.target_encoder_tau <= 1:
            raise ValueError(f"target_encoder_tau must be in (0, 1], got {self.target_encoder_tau}.")
        if not 0 < self.actor_min_std < self.actor_max_std:
            raise ValueError(
                "need 0 < actor_min_std < actor_max_std, got "
                f"{self.actor_min_std} and {self.actor_max_std}."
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
