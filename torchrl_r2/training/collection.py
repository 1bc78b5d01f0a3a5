"""The training collector for ``env.backend`` x ``train.collection``, rebuilt when a worker process dies.

Two choices make four ways of collecting, all built here:

- ``env.backend``: the ``num_envs`` training envs step one after the other in the
  collecting process (TorchRL ``SerialEnv``, ``"serial"``) or in a worker process each
  (``ParallelEnv``, ``"parallel"``). Each env is a
  :class:`~torchrl_r2.envs.FaultTolerantEnv`, which survives a failing *step*.
- ``train.collection`` (a registered :class:`~torchrl_r2.training.collection_modes.CollectionMode`):
  a TorchRL ``Collector`` in the learner's process, which
  collects a batch and hands it over before the learner trains (``"sync"``), or an
  ``AsyncCollector``, which steps the envs in a process of its own with a copy of the
  policy and collects the next batch while the learner trains (``"async"``).

A *process* that dies (a SIGKILLed ``ParallelEnv`` worker, a segfault in a renderer,
the async collector's own process) takes the batched env with it. No
``FaultTolerantEnv`` can catch that, since the env is gone. :class:`TrainingCollection`
catches it where the batch is asked for: it shuts what is left of the collector down
(with a time limit, killing any process that does not stop), calls its ``on_restart``
hook (the Trainer counts the fault and moves its episode ids on) and builds a fresh
collector. The fresh envs start new episodes; the
:class:`~torchrl_r2.training.frames.FrameStream` closes the open ones with their
newest frame as *truncated*, exactly as after a resume. The batch being collected
when the process died is lost (it never reached replay), nothing is stored twice.

Who waits in ``async`` mode: the collector process sends a batch and waits until the
learner takes it, then collects the next one while the learner trains (TorchRL's
``MultiAsyncCollector`` protocol: one batch in flight at most). The learner trains the
updates the train ratio allows for the frames stored so far, then asks for the next
batch and waits when it is not ready. So the learner waits when it is ahead of the
data, the collector when it is ahead of the learner, and the ratio of updates to
frames is the same as in ``sync`` mode, batch by batch. The policy weights reach the
collector every ``train.weight_sync_every`` updates through the collector's weight
sync (``update_policy_weights_``): the batch in flight was acted with weights up to
that many updates (plus one batch) old.

How each mode's collector is built (and why starting the ``async`` one never hangs) is
:mod:`~torchrl_r2.training.collection_modes`, where a new mode registers by name.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator
from functools import partial

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import AsyncCollector, BaseCollector
from torchrl.envs import EnvBase, ParallelEnv, SerialEnv
from torchrl.envs.utils import ExplorationType

from torchrl_r2._torchrl_compat import parallel_env_workers
from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.envs import FaultTolerantEnv
from torchrl_r2.training.collection_modes import COLLECTION_MODES, WorkerStartError, kill_process
from torchrl_r2.training.run_config import RunConfig
from torchrl_r2.training.run_env import make_run_env

__all__ = ["TrainingCollection", "WorkerFaultError", "WorkerStartError", "make_batched_env"]

log = logging.getLogger(__name__)

# Seconds a broken collector gets to shut down before its processes are killed.
_SHUTDOWN_TIMEOUT = 10.0


class WorkerFaultError(RuntimeError):
    """The collector's processes died ``max_restarts`` times in a row, with no batch collected in between."""


def make_batched_env(
    model: R2DreamerConfig, config: RunConfig, count: int, seed: int, backend: str = "serial"
) -> EnvBase:
    """``count`` fault-tolerant envs of ``config.env.task`` (env ``i`` seeded ``seed + i``), batched by ``backend``.

    Built from module-level callables only, so the factory pickles into a worker
    process (``functools.partial(make_batched_env, model, config, count, seed, backend)``).

    Args:
        model (R2DreamerConfig): Gives the latent sizes of the state primer.
        config (RunConfig): The task and its settings.
        count (int): Envs. One env with ``backend="serial"`` is returned unbatched.
        seed (int): Seed of env 0.
        backend (str, optional): ``"serial"`` (``SerialEnv``) or ``"parallel"``
            (``ParallelEnv``, one worker process per env). Defaults to ``"serial"``.

    Returns:
        The env: each sub-env a :class:`~torchrl_r2.envs.FaultTolerantEnv`.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig
        >>> from torchrl_r2.training import RunEnvSettings, RunConfig
        >>> config = RunConfig(env=RunEnvSettings(task="cartpole_balance", from_pixels=False))
        >>> env = make_batched_env(R2DreamerConfig(size="tiny"), config, 2, seed=0)
        >>> type(env).__name__, env.batch_size
        ('SerialEnv', torch.Size([2]))
    """
    factories = [partial(FaultTolerantEnv, partial(make_run_env, model, config, seed + i)) for i in range(count)]
    if backend == "serial":
        # A failing env ends its episode as truncated and is rebuilt (torchrl_r2.envs.faults).
        return factories[0]() if count == 1 else SerialEnv(count, factories)
    if backend == "parallel":
        return ParallelEnv(count, factories)
    raise ValueError(f"env.backend={backend!r} is unknown; choose 'serial' or 'parallel'.")


class TrainingCollection:
    """Iterate the training collector of a run; rebuild it when one of its processes dies.

    Args:
        model (R2DreamerConfig): The learner's sizes (the envs' state primer).
        config (RunConfig): ``env.num_envs``, ``train.steps_per_collect``, ``env.backend``,
            ``collection``, ``weight_sync_every`` and ``device`` are read.
        policy (TensorDictModuleBase): The acting policy. ``sync`` acts with it
            directly; ``async`` sends the collector process a copy and keeps it
            up to date (:meth:`updated`).
        seed (Callable[[], int]): Seed of env 0 of the next collector built (the
            Trainer gives ``seed + frames``, so a rebuilt env starts new episodes).

    Keyword Args:
        on_restart (Callable[[], None], optional): Called after a broken collector
            was shut down and before the new one is built.
        max_restarts (int, optional): Rebuilds in a row without a batch collected
            in between after which :class:`WorkerFaultError` ends the run (a
            persistent bug should not loop). Defaults to ``3``.

    Attributes:
        mode (CollectionMode): The registered mode of ``train.collection``, which builds the collector.
        collector (BaseCollector): The current collector.
        restarts (int): Collectors rebuilt so far.
        wait_seconds (float): Time the learner spent waiting for batches.

    Examples:
        Building envs needs dm_control, so this is a sketch::

            collection = TrainingCollection(model, config, agent.policy, lambda: 0)
            for batch in collection:  # [num_envs, steps_per_collect]
                ...
                collection.updated(updates)
            collection.shutdown()
    """

    def __init__(
        self,
        model: R2DreamerConfig,
        config: RunConfig,
        policy: TensorDictModuleBase,
        seed: Callable[[], int],
        *,
        on_restart: Callable[[], None] | None = None,
        max_restarts: int = 3,
    ):
        if max_restarts < 1:
            raise ValueError(f"max_restarts must be >= 1, got {max_restarts}.")
        self.model, self.config, self.policy = model, config, policy
        self._seed, self._on_restart, self.max_restarts = seed, on_restart, max_restarts
        self.restarts = 0
        self.wait_seconds = 0.0
        self._synced_at = 0
        self.mode = COLLECTION_MODES.get(config.train.collection)
        self.collector = self._build()
        self._iterator: Iterator[TensorDictBase] | None = None

    @property
    def is_async(self) -> bool:
        """Whether the collector steps the envs in a process of its own (``async``: ``mode.own_process``)."""
        return self.mode.own_process

    def _build(self) -> BaseCollector:
        config = self.config
        seed = self._seed()
        if self.restarts:  # a fresh set of episodes, even when no frame came in between
            seed += 1_000_003 * self.restarts
        make_env = partial(make_batched_env, self.model, config, config.env.num_envs, seed, config.env.backend)
        kwargs = dict(
            frames_per_batch=config.env.num_envs * config.train.steps_per_collect,
            total_frames=-1,
            exploration_type=ExplorationType.RANDOM,
            storing_device="cpu",
            env_device="cpu",
            policy_device=config.device,
        )
        return self.mode.build(make_env, self.policy, **kwargs)

    def __iter__(self) -> Iterator[TensorDictBase]:
        """Yield collector batches, ``[num_envs, steps_per_collect]`` (``[t]`` for a single serial env)."""
        in_a_row = 0
        while True:
            start = time.perf_counter()
            try:
                if self._iterator is None:
                    self._iterator = iter(self.collector)
                data = next(self._iterator)
            except Exception as error:
                dead = self.dead_processes()
                if not dead:
                    raise
                in_a_row += 1
                if in_a_row > self.max_restarts:
                    raise WorkerFaultError(
                        f"the training collector's processes died {in_a_row} times in a row "
                        f"(max_restarts={self.max_restarts}); the last failure is chained below."
                    ) from error
                self._restart(error, dead)
                continue
            finally:
                self.wait_seconds += time.perf_counter() - start
            in_a_row = 0
            yield data

    def _restart(self, error: Exception, dead: list[str]) -> None:
        log.warning(
            "training collector lost %s (%s: %s); collector rebuilt, its episodes end as truncated",
            ", ".join(dead),
            type(error).__name__,
            error,
        )
        self.shutdown(broken=True)
        self.restarts += 1
        if self._on_restart is not None:
            self._on_restart()
        self.collector = self._build()
        self._iterator = None

    def updated(self, updates: int) -> None:
        """The learner reached ``updates``: in ``async`` mode, send the weights every ``weight_sync_every``.

        Args:
            updates (int): Learner updates so far.
        """
        if not self.is_async or updates - self._synced_at < self.config.train.weight_sync_every:
            return
        if self.dead_processes():  # no one to wait for: the next batch asked for rebuilds the collector
            return
        try:
            # Waits for the collector's acknowledgement (TorchRL's shared-memory weight sync).
            self.collector.update_policy_weights_(self.policy)
        except Exception:
            if not self.dead_processes():
                raise
            return  # it died meanwhile: the next batch asked for rebuilds the collector
        self._synced_at = updates

    # ------------------------------------------------------------ processes
    def processes(self) -> list:
        """The live worker processes: the ``ParallelEnv`` workers (``sync``) or the collector's process (``async``).

        Their ``pid`` is what a test kills.
        """
        if self.is_async:
            return list(getattr(self.collector, "procs", []))
        return parallel_env_workers(self.collector.env)

    def dead_processes(self) -> list[str]:
        """``"pid P (exit code C)"`` for each worker process that has ended (closed ones included)."""
        dead = []
        for process in self.processes():
            if getattr(process, "_closed", False):
                dead.append("a closed worker process")
                continue
            try:
                code = process.exitcode
            except ValueError:  # closed meanwhile
                code = "closed"
            if code is not None:
                dead.append(f"pid {process.pid} (exit code {code})")
        return dead

    def shutdown(self, *, broken: bool = False) -> None:
        """Shut the collector down.

        Args:
            broken (bool, optional): One of its processes died (also assumed when
                :meth:`dead_processes` finds one). The shutdown then
                runs in a helper thread and gets ``10`` seconds, after which the
                processes still alive are killed, so a half-dead env cannot hang the
                run. A healthy collector closes in this thread (its envs' renderers
                belong to it). Defaults to ``False``.
        """
        collector, processes = self.collector, self.processes()
        broken = broken or bool(self.dead_processes())
        errors: list[BaseException] = []

        def close():
            try:
                if isinstance(collector, AsyncCollector):
                    collector.shutdown(timeout=_SHUTDOWN_TIMEOUT, raise_on_error=not broken)
                else:
                    collector.shutdown(raise_on_error=not broken)
            except BaseException as error:  # a broken env may not close cleanly
                if not broken:
                    raise
                errors.append(error)

        if not broken:
            close()
            return
        thread = threading.Thread(target=close, name="collector-shutdown", daemon=True)
        thread.start()
        thread.join(_SHUTDOWN_TIMEOUT)
        if thread.is_alive() or errors:
            log.warning(
                "the broken training collector did not shut down cleanly (%s); killing its processes",
                errors[0] if errors else f"still closing after {_SHUTDOWN_TIMEOUT:.0f} s",
            )
        for process in processes:
            kill_process(process)
