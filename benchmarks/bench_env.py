"""Pixel env throughput: ``make_env`` (DMC, Meta-World, Atari, Crafter or Memory Maze) against the raw simulator loop.

DMC: one agent step of the raw loop is ``action_repeat`` ``env.step`` calls plus one
``physics.render(size, size, camera_id)`` (the camera ``make_env`` renders), the least
work any wrapper can do. Any ``make_env`` name works, the DMC-Subtle tasks included
(their raw loop steps :func:`~torchrl_r2.envs.load_subtle_env`).
Meta-World (``--task assembly-v3``): the raw loop is the reference's recipe, the task env
built with ``render_mode="rgb_array", camera_name="corner2"``, the camera moved, and per
agent step ``action_repeat`` ``env.step`` calls plus one ``np.flip(env.render(), 0)``
(gymnasium's default renderer): the same frames as ours, which the run checks pixel for
pixel (``frame_max_abs_diff``; ``--frame-check all`` checks all 50 tasks).
``--render-variants`` also times renderer settings that change the image (shadow map
size, MSAA, shadows off) with their pixel differences from the reference frame.
Atari (``--task atari_pong``): the raw loop is ``ale_py.ALEInterface`` with the suite's
settings, and per agent step ``action_repeat`` ``ale.act`` calls, the screens of the last
two frames read with ``getScreenRGB``, their ``np.maximum`` and one PIL bilinear resize:
the least work that gives our observation (``frame_max_abs_diff`` compares the frames).
Memory Maze (``--task memory_maze_9x9``): the raw loop is the dm_env task
(``memory_maze.tasks.<task>(seed=0, camera_resolution=size)``), per agent step
``action_repeat`` ``env.step(random index)`` calls (each renders the camera) and a reset
at the episode's end; the run checks that our frames equal the task's ``"image"``
(``frame_max_abs_diff``). ``--action-repeat`` defaults to the suite's (2; Memory Maze 1).

The two are timed in the same process, interleaved A B A B, with one torch thread; the
ratio (torchrl_r2 / raw, of the per-method medians; per-round ratios are reported too) is
the figure of merit (DMC target >= 0.9). ``cpu_ratio`` is the same comparison in CPU time
per agent step (all threads of the process), which waiting for a core on a shared
machine does not inflate. ``--parallel K`` also times TorchRL's
``ParallelEnv`` over K ``make_env`` workers (total agent steps/s).

Crafter (``--task crafter_reward``): the raw loop is ``crafter.Env(size, reward=True, seed)``
and one ``env.step`` per agent step (action repeat 1, Crafter draws the frame in its step);
ours is ``make_env``'s ``env.step`` plus ``step_mdp``, the same seed and the same
precomputed random actions (one-hot for ours), each env reset when its episode ends. A
random agent dies after about 180 steps and a reset (world generation) costs about as much
as 800 steps, so resets are timed apart: ``ratio`` compares the steps only, and
``ratio_with_resets`` the whole loop (``--action-repeat`` does not apply).

Usage:
    python benchmarks/bench_env.py --steps 200 --rounds 3 --parallel 2 --out bench_env.json
    python benchmarks/bench_env.py --task crafter_reward --steps 1000 --rounds 4
    python benchmarks/bench_env.py --task reacher_subtle --steps 100 --rounds 2
    python benchmarks/bench_env.py --task assembly-v3 --steps 50 --rounds 3 --render-variants 10
    python benchmarks/bench_env.py --task atari_pong --steps 2000 --rounds 5
    python benchmarks/bench_env.py --task memory_maze_9x9 --steps 200 --rounds 4
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torchrl  # noqa: E402  (torchrl before dm_control: the other order segfaults)
from torchrl.envs import ParallelEnv  # noqa: E402
from torchrl.envs.utils import step_mdp  # noqa: E402

from torchrl_r2.envs import DMC_SUBTLE_TASKS, METAWORLD_TASKS, load_subtle_env, make_env, suite_of  # noqa: E402
from torchrl_r2.envs.atari import atari_game, is_atari_task  # noqa: E402
from torchrl_r2.envs.crafter import CRAFTER_TASKS  # noqa: E402
from torchrl_r2.envs.dmc import split_dmc_task  # noqa: E402
from torchrl_r2.envs.memory_maze import is_memory_maze_task, memory_maze_task_name  # noqa: E402
from torchrl_r2.envs.metaworld import is_metaworld_task, metaworld_task_name  # noqa: E402

_WARMUP_STEPS = 5


def _timed(run, steps: int) -> tuple[float, float]:
    """``run(steps)``'s agent steps/s (wall) and this process's CPU ms per agent step.

    CPU time counts every thread of the process (llvmpipe renders on worker threads),
    and not the time spent waiting for a core: the fairer figure on a busy machine.
    """
    cpu = time.process_time()
    rate = run(steps)
    return rate, 1000 * (time.process_time() - cpu) / steps


def _time_torchrl_r2(env, steps: int) -> float:
    """Agent steps/s of a random-action rollout from a reset done before the clock starts, as the raw loops.

    No resets within ``steps`` < 500 on DMC and Meta-World (a Memory Maze reset, about
    1.2 s, builds a new maze: the raw loop times the resets inside its steps too).
    """
    first = env.reset()
    start = time.perf_counter()
    env.rollout(steps, break_when_any_done=False, auto_reset=False, tensordict=first)
    return steps * env.batch_size.numel() / (time.perf_counter() - start)


class _RawDMCLoop:
    """The raw dm_control agent step: ``action_repeat`` physics steps and one render."""

    def __init__(self, task: str, size: int, action_repeat: int, seed: int, camera_id: int = 0):
        from dm_control import suite

        if task in DMC_SUBTLE_TASKS:
            self.env = load_subtle_env(task, random=seed)
        else:
            domain, name = split_dmc_task(task)
            self.env = suite.load(domain, name, task_kwargs={"random": seed})
        self.size = size
        self.camera_id = camera_id
        self.action_repeat = action_repeat
        spec = self.env.action_spec()
        self.rng = np.random.default_rng(seed)
        self.low, self.high, self.shape = spec.minimum, spec.maximum, spec.shape

    def run(self, steps: int) -> float:
        self.env.reset()
        start = time.perf_counter()
        for _ in range(steps):
            action = self.rng.uniform(self.low, self.high, self.shape)
            for _ in range(self.action_repeat):
                self.env.step(action)
            self.env.physics.render(self.size, self.size, camera_id=self.camera_id)
        return steps / (time.perf_counter() - start)


_CORNER2_POSITION = (0.75, 0.075, 0.7)


def _reference_metaworld_env(task: str, size: int, seed: int):
    """The reference's Meta-World env: MT1 task, corner2 camera moved, ``size`` x ``size`` frames."""
    import metaworld

    benchmark = metaworld.MT1(task, seed=seed)
    env = benchmark.train_classes[task](render_mode="rgb_array", camera_name="corner2")
    env.set_task(benchmark.train_tasks[0])
    env.model.cam_pos[env.model.camera("corner2").id] = _CORNER2_POSITION
    env.mujoco_renderer.width = env.mujoco_renderer.height = size
    env._freeze_rand_vec = False
    return env


def _reference_frame(task_env, size: int) -> np.ndarray:
    """The reference's frame of ``task_env``'s current state: gymnasium's renderer, flipped."""
    renderer = task_env.mujoco_renderer
    renderer.width = renderer.height = size
    renderer.camera_id = task_env.model.camera("corner2").id
    # gymnasium makes its context current only when it has several viewers.
    renderer._get_viewer("rgb_array").make_context_current()
    return np.flip(renderer.render("rgb_array"), 0)


def _close_reference_renderer(task_env) -> None:
    """Frees gymnasium's viewer with its own context current.

    gymnasium's ``close`` destroys the GL context but leaves the ``MjrContext`` to the
    garbage collector, which then frees its GL object ids in whatever context is current
    at that time, possibly one of our envs' (its frames then come out wrong).
    """
    renderer = task_env.mujoco_renderer
    viewer = renderer._viewers.pop("rgb_array", None)
    if viewer is not None:
        viewer.make_context_current()
        viewer.con.free()
        viewer.close()
    renderer.viewer = None


class _RawMetaWorldLoop:
    """The reference's Meta-World agent step: ``action_repeat`` env steps and one flipped render."""

    def __init__(self, task: str, size: int, action_repeat: int, seed: int):
        self.env = _reference_metaworld_env(task, size, seed)
        self.action_repeat = action_repeat
        self.rng = np.random.default_rng(seed)

    def run(self, steps: int) -> float:
        self.env.reset()
        self.env.render()  # builds the viewer on the first call
        self.env.mujoco_renderer.viewer.make_context_current()
        start = time.perf_counter()
        for _ in range(steps):
            action = self.rng.uniform(-1.0, 1.0, 4).astype(np.float32)
            for _ in range(self.action_repeat):
                *_, truncated, _ = self.env.step(action)
            np.flip(self.env.render(), 0)
            if truncated:
                self.env.reset()
        return steps / (time.perf_counter() - start)


class _RawMemoryMazeLoop:
    """The raw Memory Maze agent step: ``action_repeat`` dm_env steps (each renders), a reset at the end."""

    def __init__(self, task: str, size: int, action_repeat: int, seed: int):
        from memory_maze import tasks

        self.env = getattr(tasks, task)(seed=seed, camera_resolution=size)
        self.action_repeat = action_repeat
        self.rng = np.random.default_rng(seed)

    def run(self, steps: int) -> float:
        self.env.reset()
        start = time.perf_counter()
        for _ in range(steps):
            action = int(self.rng.integers(6))
            for _ in range(self.action_repeat):
                last = self.env.step(action).last()
                if last:
                    break
            if last:
                self.env.reset()
        return steps / (time.perf_counter() - start)


def _memory_maze_frame_max_abs_diff(task: str, size: int, steps: int = 20) -> int:
    """Largest pixel difference between our frames and the task's own ``"image"`` over ``steps`` random steps."""
    from memory_maze import tasks

    env = make_env(task, image_size=size, action_repeat=1, seed=1)
    raw = getattr(tasks, task)(seed=1, camera_resolution=size)
    td = env.reset()
    diffs = [np.abs(td["pixels"].numpy().astype(int) - raw.reset().observation["image"].transpose(2, 0, 1)).max()]
    for index in np.random.default_rng(0).integers(6, size=steps):
        td["action"] = torch.nn.functional.one_hot(torch.tensor(int(index)), 6).bool()
        td = env.step(td)["next"]
        image = raw.step(int(index)).observation["image"].transpose(2, 0, 1)
        diffs.append(np.abs(td["pixels"].numpy().astype(int) - image).max())
    env.close()
    raw.close()
    return int(max(diffs))


def _frame_max_abs_diff(task: str, size: int, steps: int = 3) -> int:
    """Largest pixel difference between our frames and the reference's, over ``steps`` random steps."""
    env = make_env(task, image_size=size)
    env.reset()
    diffs = []
    for step in range(steps + 1):
        if step:
            env.rand_step()
        ours = env.base_env.render().astype(int)
        diffs.append(int(np.abs(ours - _reference_frame(env.base_env.task_env, size)).max()))
    _close_reference_renderer(env.base_env.task_env)
    env.close()
    return max(diffs)


def _render_variants(task: str, size: int, renders: int) -> dict:
    """Renders/s and pixel differences from the reference frame of settings that change the image."""
    import mujoco

    variants = {
        "reference (shadow 4096, MSAA 4)": {},
        "shadow 2048": {"shadowsize": 2048},
        "shadow 1024": {"shadowsize": 1024},
        "no MSAA": {"offsamples": 0},
        "no shadows": {"shadows": False},
        "no shadows, no MSAA": {"offsamples": 0, "shadows": False},
    }
    task_env = _reference_metaworld_env(task, size, seed=0)
    vis = task_env.model.vis
    defaults = {"shadowsize": vis.quality.shadowsize, "offsamples": vis.quality.offsamples}
    renderers = {}
    for name, settings in variants.items():
        vis.quality.shadowsize = settings.get("shadowsize", defaults["shadowsize"])
        vis.quality.offsamples = settings.get("offsamples", defaults["offsamples"])
        renderers[name] = mujoco.Renderer(task_env.model, size, size)
        renderers[name].scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        renderers[name].scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = settings.get("shadows", True)
    vis.quality.shadowsize, vis.quality.offsamples = defaults["shadowsize"], defaults["offsamples"]
    camera = task_env.model.camera("corner2").id
    task_env.reset()
    rng = np.random.default_rng(0)
    seconds, cpu_seconds = dict.fromkeys(variants, 0.0), dict.fromkeys(variants, 0.0)
    diffs = {name: [] for name in variants}
    for _ in range(renders):
        for _ in range(2):
            task_env.step(rng.uniform(-1.0, 1.0, 4).astype(np.float32))
        reference = _reference_frame(task_env, size).astype(int)
        for name, renderer in renderers.items():
            start, cpu = time.perf_counter(), time.process_time()
            renderer.update_scene(task_env.data, camera=camera)
            frame = np.flip(renderer.render(), 0).astype(int)
            seconds[name] += time.perf_counter() - start
            cpu_seconds[name] += time.process_time() - cpu
            diffs[name].append(np.abs(frame - reference))
    result = {}
    for name, renderer in renderers.items():
        diff = np.stack(diffs[name])
        result[name] = {
            "renders_per_s": renders / seconds[name],
            "cpu_ms_per_render": 1000 * cpu_seconds[name] / renders,
            "mean_abs_diff": float(diff.mean()),
            "max_abs_diff": int(diff.max()),
            "fraction_of_pixels_changed": float((diff.max(-1) > 0).mean()),
        }
        renderer.close()
    _close_reference_renderer(task_env)
    task_env.close()
    return result


class _Clock:
    """Wall and CPU seconds of the steps and of the resets of one Crafter loop."""

    def __init__(self):
        self.seconds = {"step": 0.0, "reset": 0.0}
        self.cpu = {"step": 0.0, "reset": 0.0}
        self.resets = 0

    def time(self, part: str, call):
        start, cpu = time.perf_counter(), time.process_time()
        out = call()
        self.seconds[part] += time.perf_counter() - start
        self.cpu[part] += time.process_time() - cpu
        self.resets += part == "reset"
        return out

    def rates(self, steps: int) -> dict:
        total = self.seconds["step"] + self.seconds["reset"]
        return {
            "steps_per_s": steps / self.seconds["step"],
            "steps_per_s_with_resets": steps / total,
            "cpu_ms_per_step": 1000 * self.cpu["step"] / steps,
            "reset_s": self.seconds["reset"] / max(self.resets, 1),
            "resets": self.resets,
        }


def _crafter_raw(task: str, size: int, actions: np.ndarray, seed: int) -> dict:
    """Crafter's own loop over ``actions``: ``env.step`` per agent step, ``env.reset`` at each end."""
    import crafter

    env = crafter.Env(size=(size, size), reward=task == "crafter_reward", seed=seed)
    clock = _Clock()
    clock.time("reset", env.reset)
    for action in actions.tolist():
        *_, done, _ = clock.time("step", functools.partial(env.step, action))
        if done:
            clock.time("reset", env.reset)
    return clock.rates(len(actions))


def _crafter_ours(task: str, size: int, actions: np.ndarray, seed: int) -> dict:
    """``make_env``'s loop over the same actions: ``env.step`` and ``step_mdp``, ``env.reset`` at each end."""
    env = make_env(task, image_size=size, seed=seed)
    one_hot = torch.eye(env.action_spec.shape[-1])
    clock = _Clock()
    td = clock.time("reset", env.reset)
    for action in actions.tolist():
        td["action"] = one_hot[action]
        td = clock.time("step", lambda: step_mdp(env.step(td)))
        if td["done"].item():
            td = clock.time("reset", env.reset)
    env.close()
    return clock.rates(len(actions))


def measure_crafter(task: str, *, steps: int = 1000, rounds: int = 3, image_size: int = 64) -> dict:
    """Times ``make_env(task)`` and Crafter's own loop, interleaved A B A B; returns the JSON dict.

    Round ``r`` gives both loops the seed ``r`` and the same ``steps`` uniform random actions.
    """
    measured = []
    for round_ in range(rounds):
        actions = np.random.default_rng(round_).integers(17, size=steps)
        ours = _crafter_ours(task, image_size, actions, seed=round_)
        raw = _crafter_raw(task, image_size, actions, seed=round_)
        measured.append(
            {
                "torchrl_r2": ours,
                "raw": raw,
                "ratio": ours["steps_per_s"] / raw["steps_per_s"],
                "ratio_with_resets": ours["steps_per_s_with_resets"] / raw["steps_per_s_with_resets"],
                "cpu_ratio": raw["cpu_ms_per_step"] / ours["cpu_ms_per_step"],
            }
        )
    names = ("steps_per_s", "steps_per_s_with_resets", "cpu_ms_per_step", "reset_s")
    result = {
        "benchmark": "crafter_pixel_env_throughput",
        "unit": "agent_steps_per_s",
        "task": task,
        "image_size": image_size,
        "action_repeat": 1,
        "steps_per_measurement": steps,
        "rounds": measured,
        **{
            side: {name: statistics.median(r[side][name] for r in measured) for name in names}
            for side in ("torchrl_r2", "raw")
        },
    }
    for name in ("ratio", "ratio_with_resets", "cpu_ratio"):
        result[name] = statistics.median(r[name] for r in measured)
    result["env"] = _machine()
    return result


def _machine() -> dict:
    return {
        "torch": torch.__version__,
        "torchrl": torchrl.__version__,
        "torch_threads": torch.get_num_threads(),
        "cpus": os.cpu_count(),
        "machine": platform.machine(),
        "mujoco_gl": os.environ["MUJOCO_GL"],
        "load_average_after": list(os.getloadavg()),
    }


def _time_fixed_actions(env, steps: int) -> float:
    """Agent steps/s of ``env.rollout`` under a policy that reads pre-drawn one-hot actions.

    ``rollout(steps)``'s default random policy is ``action_spec.rand()``, which costs
    TorchRL about 0.2 ms a step (a Composite and a TensorDict built per call): a fifth of
    an Atari step, whereas the raw loop draws an index from NumPy.
    """
    count = env.action_spec.shape[-1]
    actions = torch.nn.functional.one_hot(torch.randint(count, (steps + 1,)), count).float()
    step = iter(range(steps + 1))

    def policy(td):
        return td.set("action", actions[next(step)])

    env.reset()
    start = time.perf_counter()
    env.rollout(steps, policy, break_when_any_done=False)
    return steps / (time.perf_counter() - start)


def _time_base_env_step(env, steps: int) -> float:
    """Agent steps/s of the bare :class:`~torchrl_r2.envs.atari.AtariEnv`'s ``step`` (index actions, no transforms)."""
    base = env.base_env
    actions = torch.randint(base.action_spec.n, (steps,))
    td = base.reset()
    start = time.perf_counter()
    for action in actions:
        td["action"] = action
        td = base.step(td)["next"]
        if td["done"].item():
            td = base.reset()
    return steps / (time.perf_counter() - start)


class _RawAtariLoop:
    """The raw ALE agent step: ``action_repeat`` ``act`` calls, two screen reads, their max, one resize."""

    def __init__(self, task: str, size: int, action_repeat: int, seed: int):
        import ale_py

        ale_py.ALEInterface.setLoggerMode(ale_py.LoggerMode.Error)
        self.ale = ale_py.ALEInterface()
        self.ale.setInt("random_seed", seed)
        self.ale.setFloat("repeat_action_probability", 0.0)
        self.ale.loadROM(ale_py.roms.get_rom_path(atari_game(task)))
        self.actions = self.ale.getMinimalActionSet()
        self.size, self.action_repeat = size, action_repeat
        self.rng = np.random.default_rng(seed)
        self.screens = np.zeros((2, *self.ale.getScreenDims(), 3), dtype=np.uint8)

    def frame(self) -> np.ndarray:
        """The max of the last two screens read, resized: ``(size, size, 3)``."""
        from PIL import Image

        image = Image.fromarray(np.maximum(self.screens[0], self.screens[1]))
        return np.asarray(image.resize((self.size, self.size), Image.BILINEAR))

    def step(self, index: int) -> float:
        reward = 0.0
        for repeat in range(self.action_repeat):
            reward += self.ale.act(self.actions[index])
            if repeat >= self.action_repeat - 2:
                self.ale.getScreenRGB(self.screens[repeat - self.action_repeat + 2])
        return reward

    def run(self, steps: int) -> float:
        self.ale.reset_game()
        start = time.perf_counter()
        for _ in range(steps):
            self.step(int(self.rng.integers(len(self.actions))))
            self.frame()
            if self.ale.game_over():
                self.ale.reset_game()
        return steps / (time.perf_counter() - start)


def _atari_frame_max_abs_diff(task: str, size: int, steps: int = 50) -> int:
    """Largest pixel difference between ``make_env(task)``'s frames and the raw loop's (no-ops at 0)."""
    env = make_env(task, image_size=size)
    env.base_env.noop_max = 0
    raw = _RawAtariLoop(task, size, env.base_env.action_repeat, seed=0)
    env.reset()
    raw.ale.reset_game()
    worst, td = 0, env.reset()
    for index in np.random.default_rng(1).integers(len(raw.actions), size=steps):
        td["action"] = torch.nn.functional.one_hot(torch.tensor(int(index)), len(raw.actions))
        td = env.step(td)["next"]
        raw.step(int(index))
        diff = np.abs(td["pixels"].numpy().transpose(1, 2, 0).astype(int) - raw.frame().astype(int)).max()
        worst = max(worst, int(diff))
    env.close()
    return worst


def measure(
    task: str = "walker_walk",
    *,
    steps: int = 200,
    rounds: int = 3,
    image_size: int = 64,
    action_repeat: int | None = None,
    parallel: int = 0,
    frame_check: str = "task",
    render_variants: int = 0,
) -> dict:
    """Times ``make_env(task)`` and the raw loop, interleaved; returns the JSON dict.

    ``frame_check`` (``"task"``, ``"all"``, ``"none"``) applies to Meta-World and
    Memory Maze tasks, ``render_variants`` to Meta-World (see the module docstring).
    ``action_repeat=None`` takes the suite's.
    """
    metaworld, atari = is_metaworld_task(task), is_atari_task(task)
    memory_maze = is_memory_maze_task(task)
    if metaworld:
        task = metaworld_task_name(task)
    if memory_maze:
        task = memory_maze_task_name(task)
    if action_repeat is None:
        action_repeat = suite_of(task).action_repeat
    env = make_env(task, image_size=image_size, action_repeat=action_repeat)
    if metaworld:
        camera_id = None
        raw = _RawMetaWorldLoop(task, image_size, action_repeat, seed=0)
    elif atari:
        camera_id = None
        raw = _RawAtariLoop(task, image_size, action_repeat, seed=0)
    elif memory_maze:
        camera_id = None
        raw = _RawMemoryMazeLoop(task, image_size, action_repeat, seed=0)
    else:
        camera_id = env.base_env.camera_id
        raw = _RawDMCLoop(task, image_size, action_repeat, seed=0, camera_id=camera_id)
    _time_torchrl_r2(env, _WARMUP_STEPS)
    raw.run(_WARMUP_STEPS)
    measured = []
    for _ in range(rounds):
        ours, ours_cpu = _timed(functools.partial(_time_torchrl_r2, env), steps)
        theirs, theirs_cpu = _timed(raw.run, steps)
        measured.append(
            {
                "torchrl_r2": ours,
                "raw": theirs,
                "ratio": ours / theirs,
                "cpu_ms_per_step": {"torchrl_r2": ours_cpu, "raw": theirs_cpu},
                "cpu_ratio": theirs_cpu / ours_cpu,
            }
        )
        if atari:  # where the TorchRL overhead goes: the same rollout without spec.rand(), the bare env
            for name, run in (("fixed_actions", _time_fixed_actions), ("base_env_step", _time_base_env_step)):
                rate, _ = _timed(functools.partial(run, env), steps)
                measured[-1][f"torchrl_r2_{name}"] = rate
                measured[-1][f"ratio_{name}"] = rate / theirs
    suite = "metaworld" if metaworld else "atari" if atari else "memorymaze" if memory_maze else "dmc"
    result = {
        "benchmark": f"{suite}_pixel_env_throughput",
        "unit": "agent_steps_per_s",
        "task": task,
        "image_size": image_size,
        "action_repeat": action_repeat,
        "camera_id": camera_id,
        "steps_per_measurement": steps,
        "rounds": measured,
        "torchrl_r2": statistics.median(r["torchrl_r2"] for r in measured),
        "raw": statistics.median(r["raw"] for r in measured),
    }
    result["ratio"] = result["torchrl_r2"] / result["raw"]
    result["ratio_median_of_rounds"] = statistics.median(r["ratio"] for r in measured)
    for name in ("fixed_actions", "base_env_step") if atari else ():
        result[f"ratio_{name}"] = statistics.median(r[f"ratio_{name}"] for r in measured)
    result["cpu_ms_per_step"] = {
        name: statistics.median(r["cpu_ms_per_step"][name] for r in measured) for name in ("torchrl_r2", "raw")
    }
    # Speed ratio in CPU time (raw CPU per step / ours): > 1 means ours does less work.
    result["cpu_ratio"] = result["cpu_ms_per_step"]["raw"] / result["cpu_ms_per_step"]["torchrl_r2"]
    if parallel > 0:
        workers = ParallelEnv(
            parallel,
            [
                functools.partial(make_env, task, image_size=image_size, action_repeat=action_repeat, seed=seed)
                for seed in range(parallel)
            ],
        )
        _time_torchrl_r2(workers, _WARMUP_STEPS)
        result["parallel"] = {"workers": parallel, "total_agent_steps_per_s": _time_torchrl_r2(workers, steps)}
        result["parallel"]["ratio_to_raw_single"] = result["parallel"]["total_agent_steps_per_s"] / result["raw"]
        workers.close()
    env.close()
    if metaworld:
        _close_reference_renderer(raw.env)
        raw.env.close()
    if memory_maze:
        raw.env.close()
        if frame_check != "none":
            result["frame_max_abs_diff"] = {task: _memory_maze_frame_max_abs_diff(task, image_size)}
    if metaworld and frame_check != "none":
        tasks = METAWORLD_TASKS if frame_check == "all" else (task,)
        result["frame_max_abs_diff"] = {name: _frame_max_abs_diff(name, image_size) for name in tasks}
    if atari and frame_check != "none":
        result["frame_max_abs_diff"] = {task: _atari_frame_max_abs_diff(task, image_size)}
    if metaworld and render_variants:
        result["render_variants"] = _render_variants(task, image_size, render_variants)
    result["env"] = _machine()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--task",
        default="walker_walk",
        help="a DMC (DMC-Subtle), Meta-World (assembly-v3), Atari (atari_pong), Crafter (crafter_reward) or "
        "Memory Maze (memory_maze_9x9) task",
    )
    parser.add_argument("--steps", type=int, default=200, help="agent steps per measurement")
    parser.add_argument("--rounds", type=int, default=3, help="A B rounds (interleaved)")
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--action-repeat", type=int, default=None, help="default: the suite's")
    parser.add_argument("--parallel", type=int, default=0, help="ParallelEnv workers (0: skip)")
    parser.add_argument(
        "--frame-check",
        default="task",
        choices=("task", "all", "none"),
        help="Meta-World: compare our frames with the reference's for this task, all 50, or none; "
        "Memory Maze: with the task's own images (task or none)",
    )
    parser.add_argument(
        "--render-variants",
        type=int,
        default=0,
        metavar="N",
        help="Meta-World: also time N renders of image-changing renderer settings (0: skip)",
    )
    parser.add_argument("--out", default=None, help="also write the JSON here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.task in CRAFTER_TASKS:
        result = measure_crafter(args.task, steps=args.steps, rounds=args.rounds, image_size=args.image_size)
    else:
        result = measure(
            args.task,
            steps=args.steps,
            rounds=args.rounds,
            image_size=args.image_size,
            action_repeat=args.action_repeat,
            parallel=args.parallel,
            frame_check=args.frame_check,
            render_variants=args.render_variants,
        )
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
