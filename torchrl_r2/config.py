"""Configuration of the R2-Dreamer learner: paper defaults and model sizes.

Every hyperparameter lives in exactly one field, with its default. The fields every
method shares are :class:`R2DreamerConfig`'s own; ``method`` holds the selected
representation method's settings (a :class:`~torchrl_r2.settings.MethodSettings`,
``R2DreamerConfig(method="dreamerpro").method`` is a
:class:`~torchrl_r2.settings.DreamerProSettings`), and ``loss_weights`` the weights of
the terms every method shares (:class:`~torchrl_r2.settings.LossWeights`). The Hydra
recipe of ``examples/`` takes the class as its ``model`` node
(:mod:`torchrl_r2.training.recipe`), with the method a config group: ``model/method=dreamer``,
``model.method.lambda_reconstruction=2``, ``model.loss_weights.loss_model_reward=0.5``.
Sizes are overlays that set widths only.

The method is looked up by name in the registry (:mod:`torchrl_r2.methods`, which this
module imports, so the built-in methods are registered whenever a config can be built);
the modules of methods from outside the package are named in ``method_modules``.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field

from torchrl_r2.methods import get_method, method_names
from torchrl_r2.settings import BarlowTwinsSettings, LossWeights, MethodSettings, WorldModelWeights
from torchrl_r2.validation import check_fields, check_number

__all__ = [
    "ENCODERS",
    "MODEL_SIZES",
    "ModelSize",
    "OPTIMIZERS",
    "R2DreamerConfig",
    "STRAIGHT_THROUGH_ESTIMATORS",
    "import_method_modules",
    "method_settings",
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


#: The authors' sizes (their ``configs/model/size*.yaml``) plus a CPU "tiny".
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
        method (MethodSettings): The representation method's settings: the instance of
            a registered method's settings class (:func:`~torchrl_r2.methods.method_names`),
            whose ``name`` selects the method. A name gives its default settings and a
            mapping with a ``"name"`` its settings (a saved config, a Hydra node):
            ``"r2dreamer"`` (Barlow Twins, :class:`~torchrl_r2.settings.BarlowTwinsSettings`),
            ``"dreamer"`` (a decoder), ``"infonce"`` (contrastive, Dreamer-InfoNCE),
            ``"dreamerpro"`` (SwAV prototypes with augmentation, pixels only) or
            ``"none"`` (no representation loss: the paper's "Dreamer without decoder").
            Defaults to ``BarlowTwinsSettings()``.
        method_modules (tuple[str, ...]): Modules imported before ``method`` is looked
            up: those that register methods from outside the package
            (:func:`import_method_modules`). Defaults to ``()``.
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
            and representation KL (:class:`~torchrl_r2.settings.WorldModelWeights`'
            ``kl_unimix``, the losses' ``unimix``), where ``unimix`` is the mixture the
            latents are sampled from. Defaults to ``WorldModelWeights``' (the authors'
            code: KL of the raw logits); ``0.01`` is DreamerV3's and TorchRL's KL of the
            unimix distributions.
        free_bits (float): Lower clip of each KL summed over the categoricals.
            Defaults to ``WorldModelWeights``'.
        loss_weights (LossWeights): The weights of the ``loss_*`` terms every method
            shares, each named by its term (:class:`~torchrl_r2.settings.LossWeights`;
            a mapping of its fields is converted). The method's own terms are weighed
            in ``method``; :meth:`loss_weight_table` joins the two.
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
        >>> cfg = R2DreamerConfig(size="tiny", method="dreamer")
        >>> cfg.model.deter, cfg.gamma, cfg.method
        (256, 0.996996996996997, ReconstructionSettings(name='dreamer', lambda_reconstruction=1.0))
        >>> R2DreamerConfig(method={"name": "infonce", "lambda_infonce": 2.0}).method.lambda_infonce
        2.0
    """

    size: str = "12M"
    method: MethodSettings = field(default_factory=BarlowTwinsSettings)
    method_modules: tuple[str, ...] = ()
    encoder: str = "reference"
    cnn_mults: tuple[int, ...] = (2, 3, 4, 4)
    cnn_kernel: int = 5
    mlp_layers: int = 3
    head_layers: int = 1
    unimix: float = 0.01
    straight_through: str = "gumbel"
    kl_unimix: float = WorldModelWeights.kl_unimix
    free_bits: float = WorldModelWeights.free_bits
    loss_weights: LossWeights = field(default_factory=LossWeights)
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
    optimizer: str = "laprop"
    lr: float = 4e-5
    adam_eps: float = 1e-20
    beta1: float = 0.9
    beta2: float = 0.999
    agc: float = 0.3
    warmup_updates: int = 1000

    def __post_init__(self) -> None:
        self.cnn_mults = tuple(self.cnn_mults)
        self.method_modules = tuple(self.method_modules)
        import_method_modules(self.method_modules)
        self.method = method_settings(self.method)
        if isinstance(self.loss_weights, Mapping):  # from a saved config or a Hydra node
            self.loss_weights = _loss_weights(self.loss_weights)
        self.validate()

    def validate(self) -> None:
        """Check every field; raise one error naming the field, the allowed values and the value.

        Types first (``TypeError``: an ``int`` field given ``2.5``, a number given
        ``"1e-4"``, ``method`` given something other than a registered method's
        settings), then ranges (``ValueError``; NaN and inf are refused everywhere).
        """
        check_fields(self)
        method_settings(self.method)
        if not isinstance(self.loss_weights, LossWeights):
            raise TypeError(f"loss_weights must be a LossWeights (or a dict of its fields), got {self.loss_weights!r}.")
        self.method.validate()
        self.loss_weights.__post_init__()
        if self.size not in MODEL_SIZES:
            raise ValueError(f"size={self.size!r} is unknown; choose one of {sorted(MODEL_SIZES)}.")
        for name, allowed in (
            ("encoder", ENCODERS),
            ("straight_through", STRAIGHT_THROUGH_ESTIMATORS),
            ("optimizer", OPTIMIZERS),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}={getattr(self, name)!r} is unknown; choose one of {allowed}.")
        for name in (
            "free_bits",
            "actor_entropy",
            "slow_critic_regularization",
            "agc",
            "warmup_updates",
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
                f"need 0 < actor_min_std < actor_max_std, got {self.actor_min_std} and {self.actor_max_std}."
            )

    def loss_weight_table(self) -> dict[str, float]:
        """The one loss-weight table: every ``loss_*`` entry of an update -> its weight.

        The shared rows of :attr:`loss_weights`, then the method's own
        (:meth:`MethodSettings.loss_weight_table <torchrl_r2.settings.MethodSettings.loss_weight_table>`).
        The learner builds every term's weight from it and checks each update's entries
        against it (:func:`~torchrl_r2.settings.check_loss_weights`).

        Examples:
            >>> from torchrl_r2 import R2DreamerConfig
            >>> table = R2DreamerConfig(method="dreamerpro").loss_weight_table()
            >>> table["loss_model_representation"], table["loss_model_swav"], len(table)
            (0.1, 1.0, 10)
        """
        return {**self.loss_weights.table(), **self.method.loss_weight_table()}

    @property
    def world_model_weights(self) -> WorldModelWeights:
        """The shared world-model weights for the model loss: the table's rows, ``free_bits`` and ``kl_unimix``."""
        return WorldModelWeights.from_table(
            self.loss_weight_table(), free_bits=self.free_bits, kl_unimix=self.kl_unimix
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


def import_method_modules(modules: tuple[str, ...]) -> None:
    """Import each module of ``model.method_modules``: those that register methods from outside the package.

    Raises:
        ImportError: naming the module that does not import, and why.

    Examples:
        >>> import_method_modules(("json",))
        >>> import_method_modules(("no_such_methods",))  # doctest: +NORMALIZE_WHITESPACE
        Traceback (most recent call last):
        ...
        ImportError: model.method_modules names 'no_such_methods', which does not import:
            ModuleNotFoundError: No module named 'no_such_methods'
    """
    for name in modules:
        if not isinstance(name, str) or not name:
            raise TypeError(f"model.method_modules must hold module names, got {name!r}.")
        try:
            importlib.import_module(name)
        except ImportError as error:
            raise ImportError(
                f"model.method_modules names {name!r}, which does not import: {type(error).__name__}: {error}"
            ) from error


def method_settings(value: MethodSettings | str | Mapping) -> MethodSettings:
    """The settings that ``value`` selects: a registered method's settings, its name, or a mapping with ``"name"``.

    Raises:
        ValueError: an unknown method name (the message lists the registered ones).
        TypeError: settings of a class no registered method has, a mapping without
            ``"name"`` or with a field the method's settings lack, or another type.

    Examples:
        >>> method_settings("none")
        NoRepresentationSettings(name='none')
        >>> method_settings({"lambda_barlow": 0.1})  # doctest: +NORMALIZE_WHITESPACE
        Traceback (most recent call last):
        ...
        TypeError: model.method needs a "name" (one of ('r2dreamer', ...)) besides its settings;
            got {'lambda_barlow': 0.1}.
    """
    if isinstance(value, str):
        return get_method(value).settings()
    if isinstance(value, Mapping):
        values = dict(value)
        if "name" not in values:
            raise TypeError(
                f'model.method needs a "name" (one of {method_names()}) besides its settings; got {values!r}.'
            )
        return get_method(values["name"]).settings.from_mapping(values, owner="model.method")
    if not isinstance(value, MethodSettings):
        raise TypeError(
            "model.method must be a method's settings (a MethodSettings), its name or a dict of its fields, "
            f"got {value!r}."
        )
    registered = get_method(value.name).settings
    if type(value) is not registered:
        raise TypeError(
            f"model.method: {type(value).__name__} says name={value.name!r}, whose registered settings are "
            f"{registered.__name__}."
        )
    return value


def _loss_weights(values: Mapping) -> LossWeights:
    names = [item.name for item in dataclasses.fields(LossWeights)]
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise TypeError(f"model.loss_weights has no entry {unknown[0]!r}; its entries are {names}.")
    return LossWeights(**values)
