"""Configuration of the R2-Dreamer learner: paper defaults and model sizes.

Every hyperparameter lives in exactly one field, with its default. The fields every
method shares are :class:`R2DreamerConfig`'s own; the settings of one
representation method are a nested dataclass that the method's registry entry
names (:class:`~torchrl_r2.methods.RepresentationMethod`: ``settings`` and
``settings_name``), and every registered method's settings are a field of the
config: ``R2DreamerConfig().dreamer_pro`` is a
:class:`~torchrl_r2.objectives.DreamerProConfig`. The Hydra recipe of
``examples/`` registers the same fields as its schema
(:mod:`torchrl_r2.training.recipe`, :meth:`R2DreamerConfig.recipe_schema`), so
``model.<field>`` and ``model.dreamer_pro.<field>`` are these names. Sizes are
overlays that set widths only.

This module imports the registry and the shared loss weights, not the losses.
"""
from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from torchrl_r2.loss_settings import MethodSettings, WorldModelWeights
from torchrl_r2.methods.registry import RepresentationMethod, get_method, method_settings
from torchrl_r2.validation import check_fields, check_number

__all__ = [
    "ENCODERS",
    "MODEL_SIZES",
    "ModelSize",
    "OPTIMIZERS",
    "R2DreamerConfig",
    "METHOD_FOLLOWS_REP_LOSS",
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


@dataclass
class R2DreamerConfig:
    """All learner hyperparameters, with the paper's values as defaults.

    Besides the fields below, every registered representation method with settings
    of its own adds one field, named by its entry's ``settings_name`` and holding its
    settings dataclass (a dict of its fields is converted): ``barlow_twins``
    (:class:`~torchrl_r2.objectives.BarlowTwinsConfig`, ``"r2dreamer"``),
    ``reconstruction`` (:class:`~torchrl_r2.objectives.ReconstructionConfig`,
    ``"dreamer"``), ``infonce`` (:class:`~torchrl_r2.objectives.InfoNCEConfig`) and
    ``dreamer_pro`` (:class:`~torchrl_r2.objectives.DreamerProConfig`,
    ``"dreamerpro"``), plus those of methods registered later. Every method's
    settings are kept, not only those of ``rep_loss``. That is why an instance's
    class is ``R2DreamerConfig`` extended with those fields, made when the config is
    built (:meth:`recipe_schema` gives the same class to Hydra); it is still an
    ``R2DreamerConfig`` (``isinstance``), prints, compares, copies and pickles as one.

    Args:
        size (str): A key of :data:`MODEL_SIZES`. Defaults to ``"12M"``.
        rep_loss (str): Representation objective, a registered method
            (:func:`~torchrl_r2.methods.method_names`; Hydra also ``model.method``):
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
            and representation KL (:attr:`WorldModelWeights.kl_unimix
            <torchrl_r2.loss_settings.WorldModelWeights>`, the losses' ``unimix``), where
            ``unimix`` is the mixture the latents are sampled from. Defaults to ``0.0``
            (the authors' code: KL of the raw logits); ``0.01`` is DreamerV3's and
            TorchRL's KL of the unimix distributions.
        lambda_reward (float): Reward NLL weight. Defaults to ``1.0``.
        lambda_continue (float): Continue NLL weight. Defaults to ``1.0``.
        lambda_dynamic (float): ``beta_dyn``. Defaults to ``1.0``.
        lambda_representation (float): ``beta_rep``. Defaults to ``0.1``.
        free_bits (float): Lower clip of each KL summed over the categoricals.
            Defaults to ``1.0``.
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
    kl_unimix: float = WorldModelWeights.kl_unimix
    # The terms every method shares; their defaults are those of the losses' WorldModelWeights.
    lambda_reward: float = WorldModelWeights.lambda_reward
    lambda_continue: float = WorldModelWeights.lambda_continue
    lambda_dynamic: float = WorldModelWeights.lambda_dynamic
    lambda_representation: float = WorldModelWeights.lambda_representation
    free_bits: float = WorldModelWeights.free_bits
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

    #: The fields of the registered methods' settings, ``settings_name -> class`` (set on each instance's class).
    _method_settings: ClassVar[dict[str, type[MethodSettings]]] = {}

    def __new__(cls, *args, **kwargs):
        # The class written in code makes an instance of itself with the methods' fields; a made
        # class (``dataclasses.replace`` calls it) keeps its own fields.
        made = "_config_base" in cls.__dict__
        return super().__new__(cls if made else _with_method_settings(cls))

    def __reduce__(self):
        # The instance's class is made at run time: rebuild through the base class instead.
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return (_rebuild, (_config_base(type(self)), values))

    def __post_init__(self) -> None:
        self.cnn_mults = tuple(self.cnn_mults)
        for name, settings_class in self._method_settings.items():
            value = getattr(self, name)
            if isinstance(value, Mapping):  # from a saved config or a Hydra dict
                owner = f"{type(self).__name__}.{name}"
                setattr(self, name, settings_class.from_mapping(value, owner=owner))
        self.validate()

    def validate(self) -> None:
        """Check every field; raise one error naming the field, the allowed values and the value.

        Types first (``TypeError``: an ``int`` field given ``2.5``, a number given
        ``"1e-4"``, a nested settings field given something else), then ranges
        (``ValueError``; NaN and inf are refused everywhere). ``rep_loss`` must be
        registered (:func:`~torchrl_r2.methods.method_names`).
        """
        check_fields(self)
        for name, settings_class in self._method_settings.items():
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
        if method.settings is not None and self._method_settings.get(method.settings_name) is not method.settings:
            raise ValueError(
                f"rep_loss={self.rep_loss!r} was registered after this config was built, which has no "
                f"{method.settings_name!r} settings; build the config after registering the method."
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
            kl_unimix=self.kl_unimix,
        )

    def settings_of(self, method: RepresentationMethod) -> MethodSettings | None:
        """``method``'s settings in this config (``self.<settings_name>``), ``None`` if it has none.

        Examples:
            >>> from torchrl_r2 import R2DreamerConfig
            >>> from torchrl_r2.methods import get_method
            >>> R2DreamerConfig(dreamer_pro={"shift": 2}).settings_of(get_method("dreamerpro")).shift
            2
        """
        return None if method.settings is None else getattr(self, method.settings_name)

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

    @classmethod
    def recipe_schema(cls) -> type:
        """The Hydra recipe's ``model`` node: the config's class with every registered method's settings.

        It also has ``method``, the recipe's other name of ``rep_loss``
        (``model.method=infonce``): its default is the interpolation
        :data:`METHOD_FOLLOWS_REP_LOSS`, so it reads as ``rep_loss`` unless it is set,
        and :meth:`from_recipe` takes it over ``rep_loss`` when it is set.

        Examples:
            >>> import dataclasses
            >>> from torchrl_r2 import R2DreamerConfig
            >>> names = [f.name for f in dataclasses.fields(R2DreamerConfig.recipe_schema())]
            >>> names[:2], "dreamer_pro" in names, names[-1]
            (['size', 'rep_loss'], True, 'method')
        """
        method = dataclasses.field(default=METHOD_FOLLOWS_REP_LOSS)
        return dataclasses.make_dataclass(
            cls.__name__, [("method", str, method)], bases=(_with_method_settings(cls),),
            namespace={"__module__": cls.__module__, "__doc__": "The Hydra recipe's model node."},
        )

    @classmethod
    def from_recipe(cls, values: Mapping[str, Any]) -> R2DreamerConfig:
        """The config of the recipe's ``model`` node (:meth:`recipe_schema`): ``method``, when set, is ``rep_loss``.

        Args:
            values (Mapping): The node's entries, resolved or not.

        Examples:
            >>> from torchrl_r2 import R2DreamerConfig
            >>> R2DreamerConfig.from_recipe({"method": "infonce", "infonce": {"lambda_infonce": 2.0}}).rep_loss
            'infonce'
            >>> R2DreamerConfig.from_recipe({"rep_loss": "dreamer", "method": "${.rep_loss}"}).rep_loss
            'dreamer'
        """
        values = dict(values)
        method = values.pop("method", None)
        if method is not None and method != METHOD_FOLLOWS_REP_LOSS:
            values["rep_loss"] = method
        return cls(**values)


#: The recipe's default of ``model.method``: an interpolation that reads ``model.rep_loss``.
METHOD_FOLLOWS_REP_LOSS = "${.rep_loss}"


def _config_base(config_class: type) -> type:
    """The class a config's class was made from (the class itself when it is written in code)."""
    return config_class.__dict__.get("_config_base", config_class)


def _with_method_settings(config_class: type) -> type:
    """``config_class``'s base with one field per registered method's settings (see :class:`R2DreamerConfig`)."""
    return _config_class(_config_base(config_class), tuple(method_settings().items()))


@functools.cache
def _config_class(base: type, settings: tuple[tuple[str, type[MethodSettings]], ...]) -> type:
    own = {f.name for f in dataclasses.fields(base)}
    for name, settings_class in settings:
        if name in own:
            raise ValueError(
                f"a method's settings_name {name!r} ({settings_class.__name__}) is a field of "
                f"{base.__name__} itself; register the method under another settings_name."
            )
    fields = [(name, kind, dataclasses.field(default_factory=kind)) for name, kind in settings]
    namespace = {
        "__module__": base.__module__,
        "__qualname__": base.__qualname__,
        "__doc__": base.__doc__,
        "_config_base": base,
        "_method_settings": dict(settings),
    }
    return dataclasses.make_dataclass(base.__name__, fields, bases=(base,), namespace=namespace)


def _rebuild(base: type, values: dict) -> R2DreamerConfig:
    return base(**values)


#: Deprecated (one release): the settings classes moved next to their losses (:mod:`torchrl_r2.objectives`).
_MOVED_SETTINGS = {
    "BarlowTwinsConfig": "r2dreamer",
    "ReconstructionConfig": "dreamer",
    "InfoNCEConfig": "infonce",
    "DreamerProConfig": "dreamerpro",
}


def __getattr__(name: str):
    if name in _MOVED_SETTINGS:  # the registry holds the class: no import of the losses here
        return get_method(_MOVED_SETTINGS[name]).settings
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
