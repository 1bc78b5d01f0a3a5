"""The env a run acts in, built from its configs: one definition for the Trainer and the analysis commands."""

from __future__ import annotations

from torchrl.data import TensorSpec
from torchrl.envs import EnvBase

from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.envs import add_state_primer, make_env
from torchrl_r2.modules.action_space import ActionSpace
from torchrl_r2.training.run_config import RunConfig

__all__ = ["agent_shapes", "make_run_env", "make_task_env"]


def make_task_env(train: RunConfig, seed: int, *, from_pixels: bool | None = None) -> EnvBase:
    """``train.env.task`` built by :func:`~torchrl_r2.envs.make_env` with the run's settings, without the state primer.

    Args:
        train (RunConfig): Task, observations, image size, action repeat, episode length.
        seed (int): Env seed.
        from_pixels (bool, optional): Replaces ``train.env.from_pixels``; the Trainer's
            random baseline asks for ``False`` (the same rewards and done flags, no
            rendering). Defaults to ``None`` (the run's).

    Examples:
        >>> from torchrl_r2.training import RunEnvSettings, RunConfig
        >>> env = make_task_env(RunConfig(env=RunEnvSettings(task="cartpole_balance")), 0, from_pixels=False)
        >>> sorted(env.observation_spec.keys())
        ['is_init', 'observation']
    """
    return make_env(train.env.task, **train.env.env_fields(seed, from_pixels=from_pixels))


def make_run_env(model: R2DreamerConfig, train: RunConfig, seed: int) -> EnvBase:
    """``train.env.task`` built by :func:`~torchrl_r2.envs.make_env` with the run's settings, plus the state primer.

    The primer adds the recurrent entries (``state`` ``(stoch * classes,)``,
    ``belief`` ``(deter,)``, ``previous_action`` ``(A,)``, a one-hot for discrete
    actions) that the acting policy reads and writes.

    Args:
        model (R2DreamerConfig): Gives the latent sizes.
        train (RunConfig): Task, observations, image size, action repeat, episode length.
        seed (int): Env seed.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig
        >>> from torchrl_r2.training import RunEnvSettings, RunConfig
        >>> config = RunConfig(env=RunEnvSettings(task="cartpole_balance", from_pixels=False))
        >>> env = make_run_env(R2DreamerConfig(size="tiny"), config, 0)
        >>> env.reset()["belief"].shape
        torch.Size([256])
    """
    size = model.model
    env = make_task_env(train, seed)
    action_dim = ActionSpace.from_spec(env.action_spec).dim
    return add_state_primer(env, size.stoch * size.classes, size.deter, action_dim)


def agent_shapes(env: EnvBase, from_pixels: bool) -> tuple[TensorSpec, tuple[int, ...]]:
    """``(action_spec, observation_shape)`` that :func:`torchrl_r2.make_agent` needs for ``env``.

    Args:
        env (EnvBase): An env from :func:`make_run_env` (or :func:`~torchrl_r2.envs.make_env`).
        from_pixels (bool): Observation key ``"pixels"`` (``True``) or ``"observation"``.

    Returns:
        The env's action spec (``make_agent(action_spec=...)`` picks the actor from
        it) and the observation's shape.

    Examples:
        >>> from torchrl_r2.envs import make_env
        >>> action_spec, shape = agent_shapes(make_env("cartpole_balance", from_pixels=False), from_pixels=False)
        >>> type(action_spec).__name__, action_spec.shape, shape
        ('BoundedContinuous', torch.Size([1]), (5,))
    """
    key = "pixels" if from_pixels else "observation"
    return env.action_spec, tuple(env.observation_spec[key].shape)
