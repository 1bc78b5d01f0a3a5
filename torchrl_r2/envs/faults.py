"""Keep training when an environment fails: end the episode as truncated and rebuild the env.

A long run meets rare env failures: MuJoCo's ``PhysicsError`` ("Physics state is
invalid") after an unstable step, a renderer or driver error, or an env object that is
broken beyond repair. Without a guard one of them kills the whole run.
:class:`FaultTolerantEnv` wraps an env factory. When ``step`` raises, it returns one
transition that ends the episode as **truncated**: the last good observation,
reward 0, ``done = truncated = True``, ``terminated = False``, ``is_init`` false, and
``env_fault`` true. It then closes the broken env and builds a fresh one, which the
collector's next reset uses. A ``reset`` that raises is retried on a fresh env. After
``max_consecutive_faults`` failures with no good step in between, the original
exception is raised, since a persistent bug should not loop quietly.

The fault is reported in the data (``("next", "env_fault")``), not through a
counter on the object. Counting it therefore works the same through ``SerialEnv``,
``ParallelEnv`` workers and collectors.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from torchrl.data import Categorical
from torchrl.envs import EnvBase

from torchrl_r2._torchrl_compat import EnvHooks

__all__ = ["FAULT_KEY", "FaultTolerantEnv"]

log = logging.getLogger(__name__)

#: Observation entry, bool ``(1,)``: true on the transition that a failure ended.
FAULT_KEY = "env_fault"


class FaultTolerantEnv(EnvHooks):
    """Wrap an env factory; a failing step ends the episode as truncated and the env is rebuilt.

    Args:
        make_env (Callable[[], EnvBase]): Builds the env, with batch size ``()``.
            It is called once now and again after each failure.

    Keyword Args:
        max_consecutive_faults (int, optional): Failures in a row (no successful
            step in between) after which the exception propagates. Defaults to ``5``.

    Keys: those of the wrapped env, plus ``"env_fault"`` bool ``(1,)`` (false on reset
    and on normal steps). On a failed step the output repeats the last observation
    with ``reward`` 0, ``done``/``truncated`` true and ``terminated`` false; a
    wrapped ``"is_init"`` is false.

    Attributes:
        faults (int): Failures handled by this wrapper so far.

    Examples:
        >>> from torchrl_r2.envs import FaultTolerantEnv, make_env
        >>> env = FaultTolerantEnv(lambda: make_env("cartpole_balance", from_pixels=False))
        >>> td = env.rand_step(env.reset())
        >>> print(td["next", "env_fault"], td["next", "observation"].shape)
        tensor([False]) torch.Size([5])
    """

    def __init__(self, make_env: Callable[[], EnvBase], *, max_consecutive_faults: int = 5):
        if isinstance(max_consecutive_faults, bool) or not isinstance(max_consecutive_faults, int):
            raise TypeError(f"max_consecutive_faults must be an int, got {max_consecutive_faults!r}.")
        if max_consecutive_faults < 1:
            raise ValueError(f"max_consecutive_faults must be >= 1, got {max_consecutive_faults}.")
        env = make_env()
        if tuple(env.batch_size) != ():
            raise ValueError(
                "FaultTolerantEnv wraps one env (batch_size ()); got batch_size "
                f"{tuple(env.batch_size)}: wrap each sub-env of a SerialEnv/ParallelEnv instead."
            )
        super().__init__(device=env.device, batch_size=())
        self._make_env = make_env
        self.env = env
        self.max_consecutive_faults = max_consecutive_faults
        self.faults = 0
        self._consecutive = 0
        self._last: TensorDictBase | None = None
        self.full_action_spec = env.full_action_spec.clone()
        self.full_reward_spec = env.full_reward_spec.clone()
        self.full_done_spec = env.full_done_spec.clone()
        self.full_state_spec = env.full_state_spec.clone()
        observation = env.full_observation_spec.clone()
        observation[FAULT_KEY] = Categorical(2, shape=(1,), dtype=torch.bool, device=env.device)
        self.full_observation_spec = observation
        self._observation_keys = [k for k in env.full_observation_spec.keys(True, True)]

    def _fault(self, error: Exception, during: str) -> None:
        self.faults += 1
        self._consecutive += 1
        log.warning(
            "env failure during %s (%s: %s); %s (%d in a row, %d in total)",
            during,
            type(error).__name__,
            error,
            "episode ends as truncated, env rebuilt" if during == "step" else "env rebuilt",
            self._consecutive,
            self.faults,
        )
        if self._consecutive >= self.max_consecutive_faults:
            raise RuntimeError(
                f"the env failed {self._consecutive} times in a row (max_consecutive_faults="
                f"{self.max_consecutive_faults}); the last failure is chained below."
            ) from error
        try:
            self.env.close()
        except Exception as close_error:  # a broken env may not close cleanly
            log.warning("closing the failed env raised %s: %s", type(close_error).__name__, close_error)
        self.env = self._make_env()

    def _remember(self, output: TensorDictBase) -> TensorDictBase:
        output.set(FAULT_KEY, torch.zeros(1, dtype=torch.bool, device=self.device))
        self._last = output.select(*self._observation_keys, strict=False)
        return output

    def reset_env(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        while True:
            try:
                return self._remember(self.env.reset())
            except Exception as error:
                self._fault(error, "reset")

    def step_env(self, tensordict: TensorDictBase) -> TensorDictBase:
        try:
            # A shallow copy: the wrapped env writes its "next" into it, not into ours.
            output = self.env.step(tensordict.copy()).get("next")
        except Exception as error:
            self._fault(error, "step")
            return self._truncated_step()
        self._consecutive = 0
        return self._remember(output.select(*self._observation_keys, *self._outcome_keys(), strict=False))

    def _outcome_keys(self) -> list:
        return [*self.full_reward_spec.keys(True, True), *self.full_done_spec.keys(True, True)]

    def _truncated_step(self) -> TensorDictBase:
        # (1,) entries: the last observation again, reward 0, the episode truncated.
        output = self._last.clone()
        if "is_init" in output.keys():
            output.set("is_init", torch.zeros_like(output.get("is_init")))
        output.set(FAULT_KEY, torch.ones(1, dtype=torch.bool, device=self.device))
        output.update(self.full_reward_spec.zero())
        done = self.full_done_spec.zero()
        for key in done.keys(True, True):
            name = key if isinstance(key, str) else key[-1]
            if name in ("done", "truncated"):
                done.set(key, torch.ones_like(done.get(key)))
        return output.update(done)

    def seed_env(self, seed: int | None) -> None:
        self.env.set_seed(seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.env.close()
        super().close(raise_if_closed=raise_if_closed)
