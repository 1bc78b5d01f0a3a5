"""The action-repeat loop every suite of this package shares, below one observation per agent step.

R2-Dreamer (and DreamerV3) act with an action repeat: each agent step applies the
same action to the simulator ``action_repeat`` times, sums the rewards and looks
at one frame (the authors' ``envs/`` wrappers). :class:`ActionRepeatEnv` is that loop,
written once: a suite's env (:class:`~torchrl_r2.envs.dmc.DMCEnv`,
:class:`~torchrl_r2.envs.metaworld.MetaWorldEnv`) only says how to reset the
simulator, how to apply one frame's action, and how to observe. Rendering happens
once per agent step, after the loop, never on the frames in between; that is what
makes these envs about twice as fast as a frame skip above a pixel wrapper
(``benchmarks/RESULTS.md``, environment throughput).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, TensorSpec, Unbounded

from torchrl_r2._torchrl_compat import EnvHooks
from torchrl_r2.validation import check_env_settings

__all__ = ["ActionRepeatEnv", "FrameStep"]

_NO_FLAGS: Mapping[str, bool] = MappingProxyType({})


class FrameStep(NamedTuple):
    """What one simulator frame returns to :class:`ActionRepeatEnv`.

    Attributes:
        reward (float): The frame's reward.
        terminated (bool): The episode ended in a terminal state (continue target 0).
        truncated (bool): The simulator ended the episode without a terminal state.
        flags (Mapping[str, bool]): The per-frame values of the env's ``flag_keys``
            (Meta-World's ``success``); an agent step reports a flag when any of
            its frames set it.
    """

    reward: float
    terminated: bool = False
    truncated: bool = False
    flags: Mapping[str, bool] = _NO_FLAGS


class ActionRepeatEnv(EnvHooks):
    """A TorchRL env that repeats each action ``action_repeat`` times and observes once.

    :meth:`step` converts the action once (:meth:`_prepare_action`), then applies it
    frame by frame (:meth:`_frame_step`), summing the rewards, OR-ing the flags and
    stopping early when the simulator ends the episode; then it observes once
    (:meth:`_observe`). The episode is truncated after ``time_limit // action_repeat``
    agent steps (the reference's ``TimeLimit``); it is terminated only when a frame
    says so. Subclasses set the simulator up, call :meth:`_make_specs`, and implement
    :meth:`_reset_frame`, :meth:`_frame_step` and :meth:`_observe` (and
    ``seed_env``, TorchRL's ``_set_seed``: :class:`~torchrl_r2._torchrl_compat.EnvHooks`).

    Args:
        from_pixels (bool): Emit ``"pixels"`` (rendered) instead of ``"observation"``
            (the state vector, never rendered).
        image_size (int): Square frame size.
        action_repeat (int): Simulator frames per agent step.
        time_limit (int): Episode length in frames, at least ``action_repeat``.
        device (torch.device or str): Output device.

    Keys written (reset and step): ``"pixels"`` uint8 ``(3, image_size, image_size)``
    or ``"observation"`` float32 ``(O,)``, each of ``flag_keys`` bool ``(1,)``
    (``False`` at reset), ``"done"``, ``"terminated"``, ``"truncated"`` bool ``(1,)``;
    step also writes ``"reward"`` float32 ``(1,)``. Step reads ``"action"`` as the
    action spec gives it.

    Examples:
        >>> class Counter(ActionRepeatEnv):  # reward 1 per frame, a terminal state at frame 5
        ...     def __init__(self):
        ...         settings = dict(image_size=64, action_repeat=2, time_limit=100, device="cpu")
        ...         super().__init__(from_pixels=False, **settings)
        ...         self._make_specs(Bounded(-1.0, 1.0, shape=(1,)), state_dim=1)
        ...     def _reset_frame(self):
        ...         self.frame = 0
        ...     def _frame_step(self, action):
        ...         self.frame += 1
        ...         return FrameStep(1.0, terminated=self.frame == 5)
        ...     def _observe(self):
        ...         return torch.tensor([float(self.frame)])
        ...     def seed_env(self, seed):
        ...         pass
        >>> rollout = Counter().rollout(10)
        >>> rollout["next", "reward"].squeeze(-1).tolist(), rollout["next", "terminated"][-1].item()
        ([2.0, 2.0, 1.0], True)
    """

    def __init__(
        self,
        *,
        from_pixels: bool,
        image_size: int,
        action_repeat: int,
        time_limit: int,
        device: torch.device | str,
    ):
        check_env_settings(image_size, action_repeat, time_limit)
        super().__init__(device=device, batch_size=())
        self.from_pixels = from_pixels
        self.image_size = image_size
        self.action_repeat = action_repeat
        self.max_agent_steps = time_limit // action_repeat
        self.observation_key = "pixels" if from_pixels else "observation"
        self.flag_keys: tuple[str, ...] = ()
        self._agent_steps = 0

    def _make_specs(self, action_spec: TensorSpec, state_dim: int | None = None, flag_keys: Sequence[str] = ()) -> None:
        """Set the observation, action, reward and done specs.

        Args:
            action_spec (TensorSpec): The spec of ``"action"`` as :meth:`step_env` reads it.
            state_dim (int, optional): Size ``O`` of the state vector (used when not
                ``from_pixels``); ``None`` for a suite without one. Defaults to ``None``.
            flag_keys (sequence of str, optional): Per-step bool flags the env writes
                (:attr:`FrameStep.flags`). Defaults to ``()``.

        Raises:
            ValueError: ``from_pixels=False`` without a ``state_dim``.
        """
        size = self.image_size
        if self.from_pixels:
            observation = Bounded(0, 255, shape=(3, size, size), dtype=torch.uint8)
        elif state_dim is None:
            raise ValueError(f"{type(self).__name__} has no state vector; use from_pixels=True.")
        else:
            observation = Unbounded(shape=(state_dim,), dtype=torch.float32)
        flag = Categorical(2, shape=(1,), dtype=torch.bool)
        self.flag_keys = tuple(flag_keys)
        self.observation_spec = Composite(
            {self.observation_key: observation, **{key: flag.clone() for key in self.flag_keys}}, shape=()
        )
        self.action_spec = action_spec
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone())

    # ------------------------------------------------------------ the suite's part
    def _reset_frame(self) -> None:
        """Reset the simulator (what :meth:`_observe` reads next is the first frame)."""
        raise NotImplementedError

    def _frame_step(self, action: Any) -> FrameStep:
        """Apply one frame of ``action`` (as :meth:`_prepare_action` returned it)."""
        raise NotImplementedError

    def _observe(self) -> torch.Tensor:
        """The current observation: uint8 ``(3, H, W)`` pixels or the float32 ``(O,)`` state."""
        raise NotImplementedError

    def _prepare_action(self, action: np.ndarray) -> Any:
        """Convert the agent's action once per agent step; the identity by default."""
        return action

    # ------------------------------------------------------------ the shared loop
    def _output(
        self, reward: float | None, terminated: bool, truncated: bool, flags: dict[str, bool]
    ) -> TensorDictBase:
        # One bool tensor for the flags and the three done entries, unbound into (1,) views: one
        # allocation per step instead of one per key (Crafter has 22 flags: 82 -> 46 us a step).
        values = torch.tensor(
            [[flags.get(key, False)] for key in self.flag_keys] + [[terminated or truncated], [terminated], [truncated]]
        )
        out = dict(zip((*self.flag_keys, "done", "terminated", "truncated"), values.unbind(0)))
        out[self.observation_key] = self._observe()
        if reward is not None:
            out["reward"] = torch.tensor([reward], dtype=torch.float32)
        return TensorDict(out, batch_size=(), device=self.device)

    def reset_env(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        self._agent_steps = 0
        self._reset_frame()
        return self._output(None, False, False, {})

    def step_env(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = self._prepare_action(tensordict.get("action").detach().cpu().numpy())
        reward, flags = 0.0, {}
        for _ in range(self.action_repeat):
            frame = self._frame_step(action)
            reward += float(frame.reward)
            flags = {key: flags.get(key, False) or bool(frame.flags.get(key, False)) for key in self.flag_keys}
            if frame.terminated or frame.truncated:
                break
        self._agent_steps += 1
        terminated = bool(frame.terminated)
        truncated = not terminated and (bool(frame.truncated) or self._agent_steps >= self.max_agent_steps)
        return self._output(reward, terminated, truncated, flags)
