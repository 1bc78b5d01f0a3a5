"""Collection modes (``train.collection``): how the training collector is built, registered by name.

A mode is a :class:`CollectionMode`: a name, a builder ``build(make_env, policy, **kwargs) ->
BaseCollector`` and whether the collector steps the envs in a process of its own (then the
learner sends it the policy weights every ``train.weight_sync_every`` updates, and its
process is what :class:`~torchrl_r2.training.collection.TrainingCollection` watches). The
builder gets TorchRL's collector arguments: ``frames_per_batch``, ``total_frames``,
``exploration_type``, ``storing_device``, ``env_device`` and ``policy_device``. Its batches
must be ``[num_envs, t]`` (``[t]`` for a single serial env), as the frame stream needs.

The built-in modes are ``"sync"`` (TorchRL's ``Collector`` in the learner's process: collect,
then train, in turn) and ``"async"`` (an ``AsyncCollector``, which collects the next batch in
its own process while the learner trains; that process renders with one Mesa llvmpipe thread,
:class:`OneRenderThread`, so that its frames do not preempt the learner).
:func:`register_collection_mode` adds one; the run config accepts every registered name.

Starting the ``async`` collector never hangs and never hides why it failed. Everything its
process needs is pickled into it (TorchRL's spawn start method), so the policy and the env
factory are pickled and unpickled here first: a part that cannot travel raises here, named,
with its own error (TorchRL 0.14 drops such an error and then only reports that the worker
"failed to initialize"). A compiled policy travels without its compiled cells
(:func:`~torchrl_r2.regional_compile.set_cell`) and acts eagerly there. An error raised inside the
worker while it starts comes back with the worker's traceback (TorchRL forwards it); a
worker that dies without one is reported with its exit code. Either way the half-started
collector is torn down (its processes killed, its weight-sync queues closed) before the error
propagates, so the process exits at once (left to the garbage collector at exit, TorchRL's
shared-memory weight sync blocks the interpreter forever).
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torchrl.collectors import AsyncCollector, BaseCollector, Collector
from torchrl.weight_update import SharedMemWeightSyncScheme

from torchrl_r2.registry import Registry

__all__ = [
    "COLLECTION_MODES",
    "CollectionMode",
    "OneRenderThread",
    "WorkerStartError",
    "register_collection_mode",
]


class WorkerStartError(RuntimeError):
    """The ``async`` collector's process could not be started: what it needs cannot reach it, or it died starting."""


@dataclass(frozen=True)
class CollectionMode:
    """One value of ``train.collection``.

    Args:
        name (str): The value (``"sync"``, ``"async"``, ...).
        build (Callable[..., BaseCollector]): ``build(make_env, policy, **kwargs)``, with
            TorchRL's collector keyword arguments (see the module docstring).
        own_process (bool, optional): The collector steps the envs in a process of its
            own (its ``procs``), which gets the policy weights through the collector's
            ``update_policy_weights_``. Defaults to ``False``.

    Examples:
        >>> COLLECTION_MODES["async"].own_process, COLLECTION_MODES["sync"].own_process
        (True, False)
    """

    name: str
    build: Callable[..., BaseCollector]
    own_process: bool = False


#: The registered ``train.collection`` modes by name (``"sync"``, ``"async"``, then any registered since);
#: ``COLLECTION_MODES.get(name)`` raises listing the names.
COLLECTION_MODES: Registry[CollectionMode] = Registry(CollectionMode, label="collection={!r}", callables=("build",))


def register_collection_mode(mode: CollectionMode, *, replace: bool = False) -> CollectionMode:
    """Add a collection mode; its name becomes a valid ``train.collection``.

    Raises:
        ValueError: the name is registered already (without ``replace``).

    Examples:
        >>> from torchrl.collectors import Collector
        >>> mode = register_collection_mode(CollectionMode("sync_copy", Collector))
        >>> "sync_copy" in COLLECTION_MODES
        True
        >>> COLLECTION_MODES.unregister("sync_copy") is mode
        True
    """
    return COLLECTION_MODES.register(mode, replace=replace)


def _check_sendable(**parts) -> None:
    """Pickle and unpickle each part here, as the collector's process will: raise naming the one that fails."""
    for name, part in parts.items():
        try:
            pickle.loads(pickle.dumps(part))
        except Exception as error:
            raise WorkerStartError(
                f"train.collection='async': the collector's {name} ({type(part).__name__}) cannot be sent to "
                f"its process, which receives everything pickled: {type(error).__name__}: {error}"
            ) from error


def start_async_collector(make_env, policy, **kwargs) -> AsyncCollector:
    """An ``AsyncCollector``, or the reason it could not start, raised here with nothing left running."""
    _check_sendable(**{"env factory": make_env, "policy": policy})
    scheme = SharedMemWeightSyncScheme()
    before = set(multiprocessing.active_children())
    try:
        return AsyncCollector(make_env, policy, weight_sync_schemes={"policy": scheme}, **kwargs)
    except BaseException as error:
        started = [p for p in multiprocessing.active_children() if p not in before]
        codes = []
        for process in started:
            kill_process(process)
            codes.append(f"pid {process.pid} exit code {process.exitcode}")
        scheme.shutdown()  # now, while threads can still start: at interpreter exit it would block
        if isinstance(error, EOFError) or isinstance(error.__cause__, EOFError):
            raise WorkerStartError(
                f"train.collection='async': the collector's process died while starting, before it could "
                f"report an error ({', '.join(codes) or 'already reaped'}); its own output, if any, is on "
                "stderr above."
            ) from error
        raise


def kill_process(process) -> None:
    """Kill a worker process that is still alive and reap it (a closed one is skipped)."""
    try:
        if process.is_alive():
            process.kill()
        process.join(1.0)
    except (ValueError, AssertionError, OSError):  # closed, or not our child
        pass


class OneRenderThread:
    """An env factory that first gives Mesa's software renderer one thread in the process that calls it.

    The ``async`` collector's process renders on the cores the learner computes on.
    llvmpipe starts one render thread per core by default (``LP_NUM_THREADS``), so
    each frame briefly takes every core and preempts the learner's thread: measured on
    a 2-core AMD EPYC (AVX2), the cpu_demo learner took 0.82 s per update beside a
    render loop with the default threads and 0.68 s beside one with a single thread,
    as alone (``benchmarks/RESULTS.md``, issue 21). A value the user set is kept. The
    variable is read when a process makes its first GL context, so it is set before
    the envs are built, and only in a process other than the one that made the
    factory: the learner's own renders (its evaluations) keep every thread.

    Args:
        make_env (Callable[[], EnvBase]): The collector's env factory (picklable).

    Examples:
        >>> import os
        >>> factory = OneRenderThread(lambda: os.environ.get("LP_NUM_THREADS", "unset"))
        >>> saved = os.environ.pop("LP_NUM_THREADS", None)
        >>> factory()  # in the process that made it: left alone
        'unset'
        >>> factory.owner_pid = -1  # as in the collector's process
        >>> factory()
        '1'
        >>> os.environ["LP_NUM_THREADS"] = "3"  # a value the user set stays
        >>> factory()
        '3'
        >>> _ = os.environ.pop("LP_NUM_THREADS") if saved is None else os.environ.update(LP_NUM_THREADS=saved)
    """

    def __init__(self, make_env: Callable):
        self.make_env = make_env
        self.owner_pid = os.getpid()

    def __call__(self, *args, **kwargs):
        if os.getpid() != self.owner_pid:
            os.environ.setdefault("LP_NUM_THREADS", "1")
        return self.make_env(*args, **kwargs)


def _async_collector(make_env, policy, **kwargs) -> AsyncCollector:
    # One collector process holds all the envs: its batches are [num_envs, t], as the frame stream needs.
    return start_async_collector(
        OneRenderThread(make_env), policy, num_threads=torch.get_num_threads(), num_sub_threads=1, **kwargs
    )


register_collection_mode(CollectionMode("sync", Collector))
register_collection_mode(CollectionMode("async", _async_collector, own_process=True))
