"""Learner update time: one ``agent.update(batch)`` per method, interleaved A B A B.

One agent is built per method (``model.method``) with the same size, batch and device;
after ``--warmup`` untimed updates each, the timed rounds run one update of every
method in turn, so slow drifts of a shared machine hit all methods alike. Each
update reports wall time (``perf_counter``, CUDA synchronised) and process CPU
time; per method the median, min and max, and the ratio of medians to the first
method (``dreamer/r2dreamer`` = how many times slower Dreamer is). With
``--reference-matmul`` a fixed fp32 matmul workload is timed in the same rounds,
which gives a machine-speed unit (``r2dreamer/matmul``).

``--amp bf16`` sets ``mixed_precision`` on the learner's stepper
(:class:`torchrl_r2.stepper.R2DreamerStepper`), a bfloat16 autocast of the
forward pass on CPU and CUDA (TorchRL's own stepper applies it on CUDA only).

``--malloc retain`` (the default, as in the Trainer) keeps freed CPU memory in the heap
(:mod:`torchrl_r2.cpu_memory`); ``--malloc default`` times glibc's own behaviour.

``--methods`` takes any method names (``torchrl_r2.method_names()``):
``r2dreamer``, ``dreamer``, ``infonce``, ``dreamerpro``, ``none``.

Usage:
    python benchmarks/bench_update.py --methods r2dreamer,infonce,dreamerpro --size tiny
    python benchmarks/bench_update.py --methods r2dreamer,dreamer --size 12M \
        --batch 16 --length 64 --horizon 15 --threads 1 --rounds 3 --warmup 1 \
        --out bench_update.json
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Mapping, Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402
import torchrl  # noqa: E402

from torchrl_r2 import MODEL_SIZES, R2DreamerConfig, make_agent, make_sample, method_names  # noqa: E402
from torchrl_r2.cells import resolve_compile_mode  # noqa: E402
from torchrl_r2.config import ENCODERS  # noqa: E402
from torchrl_r2.cpu_memory import retain_freed_memory  # noqa: E402
from torchrl_r2.precision import native_bf16, resolve_mixed_precision  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import op_count  # noqa: E402

__all__ = ["count_ops", "measure", "machine_info", "main", "preset_learner", "resolve_amp"]

#: Name of the optional machine-speed workload in the results.
MATMUL = "matmul"
#: Precisions accepted by ``--amp``: float32, bf16 autocast, or what ``train.mixed_precision="auto"`` picks here.
AMP_MODES = ("none", "bf16", "auto")
#: Where the recipe's presets live (``--preset``).
CONFIGS = Path(__file__).resolve().parents[1] / "examples" / "configs"
#: CPU allocator settings accepted by ``--malloc`` (``torchrl_r2.cpu_memory``).
MALLOC_MODES = ("retain", "default")
_MATMUL_SIZE = 512
_MATMUL_REPEATS = 16


def _first_cpu() -> dict[str, str]:
    """The first processor's fields of ``/proc/cpuinfo`` (``{}`` where there is none)."""
    fields = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if not line.strip() and fields:
                    break
                name, _, value = line.partition(":")
                fields.setdefault(name.strip(), value.strip())
    except OSError:
        pass
    return fields


def _cpu_family_model(cpu: dict[str, str]) -> str | None:
    """``"family F model M"`` of an x86 CPU, else ``None``.

    One model name can hide several cores: a VM reports "AMD EPYC" for a Zen 1 (family 23
    model 1) and a Zen 3 (family 25 model 1) alike, whose vector units time differently.
    """
    if "cpu family" not in cpu or "model" not in cpu:
        return None
    return f"family {cpu['cpu family']} model {cpu['model']}"


def machine_info(device: torch.device) -> dict:
    """Versions, threads and hardware of this process (recorded with every result)."""
    cpu = _first_cpu()
    info = {
        "torch": torch.__version__,
        "torchrl": torchrl.__version__,
        "python": platform.python_version(),
        "torch_threads": torch.get_num_threads(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "cpus": os.cpu_count(),
        "cpu_model": cpu.get("model name") or platform.processor() or "unknown",
        "cpu_family_model": _cpu_family_model(cpu),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "native_bf16": native_bf16("cpu")[0],
        "machine": platform.machine(),
        "device": str(device),
    }
    if device.type == "cuda":
        info["gpu"] = torch.cuda.get_device_name(device)
    return info


def _summary(values: Sequence[float]) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def _timed(run: Callable[[], object], device: torch.device) -> tuple[float, float]:
    """``(wall_s, cpu_s)`` of one call, synchronising CUDA before and after."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    wall, cpu = time.perf_counter(), time.process_time()
    run()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return time.perf_counter() - wall, time.process_time() - cpu


def _matmul_workload(device: torch.device) -> Callable[[], torch.Tensor]:
    """A fixed fp32 matmul chain (``_MATMUL_REPEATS`` products of 512x512 matrices)."""
    generator = torch.Generator().manual_seed(0)
    # (N, N) with spectral radius ~1 so the chain stays finite.
    weight = (torch.randn(_MATMUL_SIZE, _MATMUL_SIZE, generator=generator) / _MATMUL_SIZE**0.5).to(device)
    start = torch.randn(_MATMUL_SIZE, _MATMUL_SIZE, generator=generator).to(device)

    def run() -> torch.Tensor:
        x = start
        for _ in range(_MATMUL_REPEATS):
            # (N, N)
            x = x @ weight
        return x

    return run


def _update_workload(
    method: str,
    *,
    size: str,
    batch: int,
    length: int,
    horizon: int,
    encoder: str,
    action_dim: int,
    device: torch.device,
    compile_update: bool | str,
    cudagraph: bool,
    amp: str,
    seed: int,
    model: Mapping | None = None,
) -> tuple[Callable[[], object], dict, torch.nn.Module, float]:
    """Build one agent and its batch.

    Returns:
        The update closure, its parameter counts, its loss module and the seconds of
        ``agent.stepper.warmup`` (compile / capture; ``0.0`` when it is not needed).
    """
    config = R2DreamerConfig(
        **{
            **dict(model or {}),
            "size": size,
            "method": method,
            "encoder": encoder,
            "imagination_horizon": horizon,
            "warmup_updates": 0,
        }
    )
    torch.manual_seed(seed)
    agent = make_agent(
        config,
        action_dim,
        device=device,
        compile_update=compile_update,
        cudagraph=cudagraph,
        mixed_precision=resolve_amp(amp, device) == "bf16",
    )
    # Drawn on the CPU with a seeded generator, then moved: the same batch on every device.
    sample = make_sample(
        config,
        action_dim,
        batch=batch,
        length=length,
        generator=torch.Generator().manual_seed(seed),
    ).to(device)
    warmup_s = 0.0
    mode = resolve_compile_mode(compile_update)
    if mode == "full" or (cudagraph and mode == "off"):
        # Compiles (and captures) the whole update. Regional cells compile in the first update (first_update_s).
        start = time.perf_counter()
        agent.stepper.warmup(sample)
        warmup_s = time.perf_counter() - start
    counts = agent.nets.parameter_counts()
    counts["total"] = sum(counts.values())
    return (lambda: agent.update(sample)), counts, agent.loss_module, warmup_s


def resolve_amp(amp: str, device: torch.device | str) -> str:
    """``"none"`` or ``"bf16"``: ``amp`` itself, or for ``"auto"`` what ``train.mixed_precision="auto"`` picks.

    Examples:
        >>> resolve_amp("bf16", "cpu"), resolve_amp("auto", "meta")
        ('bf16', 'none')
    """
    if amp != "auto":
        return amp
    return "bf16" if resolve_mixed_precision("auto", device).mixed_precision else "none"


def preset_learner(preset: str) -> dict:
    """The :func:`measure` keyword arguments of a recipe preset's learner (``examples/configs/preset``).

    The model's size, encoder and every other field the preset sets (``model``), the
    batch ``B x T``, the imagination horizon, ``train.compile`` and
    ``train.mixed_precision`` (as ``amp``: ``"auto"``, ``"bf16"`` or ``"none"``), and the
    action size of the preset's task (its state env's action spec).

    Args:
        preset (str): A preset's name, e.g. ``"cpu_demo"``.

    Returns:
        ``{"size", "encoder", "batch", "length", "horizon", "compile_update", "amp",
        "action_dim", "model"}``.

    Examples:
        >>> settings = preset_learner("cpu_demo")
        >>> settings["size"], settings["encoder"], settings["action_dim"]
        ('tiny', 'torchrl', 1)
    """
    import dataclasses

    import hydra
    from omegaconf import OmegaConf

    from torchrl_r2.envs import make_env
    from torchrl_r2.training.recipe import register_recipe
    from torchrl_r2.training.run_config import configs_from_dict

    register_recipe()
    with hydra.initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        composed = hydra.compose(config_name="config", overrides=[f"preset={preset}"])
    model, config = configs_from_dict(OmegaConf.to_container(composed, resolve=False), run_dir="unused")
    defaults = R2DreamerConfig()
    overrides = {
        item.name: getattr(model, item.name)
        for item in dataclasses.fields(model)
        if getattr(model, item.name) != getattr(defaults, item.name)
        and item.name not in ("size", "encoder", "imagination_horizon", "method")
    }
    env = make_env(config.env.task, from_pixels=False, action_repeat=config.env.action_repeat)
    try:
        action_dim = int(env.action_spec.shape[-1])
    finally:
        env.close()
    train = config.train
    amp = {True: "bf16", False: "none"}.get(train.mixed_precision, train.mixed_precision)
    return {
        "size": model.size,
        "encoder": model.encoder,
        "batch": train.batch_size,
        "length": train.batch_length,
        "horizon": model.imagination_horizon,
        "compile_update": train.compile,
        "amp": amp,
        "action_dim": action_dim,
        "model": overrides,
    }


def _check_arguments(methods, size, encoder, amp, device, rounds, warmup) -> None:
    if not methods:
        raise ValueError("methods must name at least one method, got an empty list.")
    unknown = [m for m in methods if m not in method_names()]
    if unknown or len(set(methods)) != len(methods):
        raise ValueError(f"methods must be distinct names from {method_names()}, got {list(methods)}.")
    if size not in MODEL_SIZES:
        raise ValueError(f"size={size!r} is unknown; choose one of {sorted(MODEL_SIZES)}.")
    if encoder not in ENCODERS:
        raise ValueError(f"encoder={encoder!r} is unknown; choose one of {ENCODERS}.")
    if amp not in AMP_MODES:
        raise ValueError(f"amp={amp!r} is unknown; choose one of {AMP_MODES}.")
    if rounds < 1 or warmup < 0:
        raise ValueError(f"need rounds >= 1 and warmup >= 0, got rounds={rounds}, warmup={warmup}.")


def measure(
    methods: Sequence[str] = ("r2dreamer", "dreamer"),
    *,
    size: str = "12M",
    batch: int = 16,
    length: int = 64,
    horizon: int = 15,
    device: str = "cpu",
    threads: int = 1,
    rounds: int = 3,
    warmup: int = 1,
    compile_update: bool | str | Sequence[str] = False,
    cudagraph: bool = False,
    amp: str = "none",
    encoder: str = "reference",
    action_dim: int = 6,
    reference_matmul: bool = False,
    seed: int = 0,
    model: Mapping | None = None,
) -> dict:
    """Time full learner updates of several methods, interleaved, in this process.

    Args:
        methods (sequence of str): Method names; the first is the ratio
            denominator. Defaults to ``("r2dreamer", "dreamer")``.
        size (str, optional): A key of ``MODEL_SIZES``. Defaults to ``"12M"``.
        batch (int, optional): Replay batch ``B``. Defaults to ``16``.
        length (int, optional): Sequence length ``T``. Defaults to ``64``.
        horizon (int, optional): Imagination horizon. Defaults to ``15``.
        device (str, optional): Torch device. Defaults to ``"cpu"``.
        threads (int, optional): ``torch.set_num_threads``. Defaults to ``1``.
        rounds (int, optional): Timed rounds (one update per method each).
            Defaults to ``3``.
        warmup (int, optional): Untimed updates per method first. Defaults to ``1``.
        compile_update (bool, str or sequence of str, optional): ``make_agent(compile_update=...)``:
            ``"off"`` / ``False``, ``"regional"`` (per-step cells) or ``"full"`` / ``True``
            (the whole update); ``"full"`` runs ``agent.stepper.warmup(batch)`` before
            timing (``warmup_s``), regional cells compile in the first untimed update
            (``first_update_s``). Several modes (e.g. ``["off",
            "regional"]``) time each method in each mode, interleaved, named
            ``"<method>[<mode>]"``. Defaults to ``False``.
        cudagraph (bool, optional): ``make_agent(cudagraph=True)`` (CUDA only; the
            stepper raises on CPU). Defaults to ``False``.
        amp (str, optional): ``"none"`` (fp32), ``"bf16"`` (stepper autocast) or
            ``"auto"`` (what ``train.mixed_precision="auto"`` picks on this device,
            :func:`resolve_amp`; the result's ``settings["amp_resolved"]``). Defaults to ``"none"``.
        encoder (str, optional): ``"reference"`` or ``"torchrl"``. Defaults to
            ``"reference"``.
        action_dim (int, optional): Action size. Defaults to ``6`` (walker).
        reference_matmul (bool, optional): Also time the fixed matmul workload in
            every round (key ``"matmul"``). Defaults to ``False``.
        seed (int, optional): Seed of the parameters and the batch. Defaults to ``0``.
        model (mapping, optional): Further :class:`~torchrl_r2.R2DreamerConfig` fields
            (e.g. ``{"cnn_kernel": 3}``; :func:`preset_learner` gives a preset's). Defaults to none.

    Returns:
        A JSON-ready dict: ``settings``; ``methods[name]`` with ``wall_s`` and
        ``cpu_s`` (per round), their ``wall`` / ``cpu`` summaries (median, min,
        max), ``parameters``, ``warmup_s`` (``stepper.warmup``: the full compile, five
        passes) and ``first_update_s`` (the first untimed update, where regional cells compile);
        ``ratios["<method>/<first>"]`` (and ``"<first>/matmul"``) with ``wall`` and ``cpu`` ratios of medians;
        ``machine`` with ``load_average_before`` / ``after``.

    Raises:
        ValueError: Unknown method, size, encoder or amp.
    """
    device = torch.device(device)
    _check_arguments(methods, size, encoder, amp, device, rounds, warmup)
    modes = (
        [resolve_compile_mode(compile_update, "compile_update")]
        if isinstance(compile_update, (bool, str))
        else [resolve_compile_mode(mode, "compile_update") for mode in compile_update]
    )
    if not modes or len(set(modes)) != len(modes):
        raise ValueError(f"compile_update must list distinct modes, got {compile_update!r}.")
    torch.set_num_threads(threads)
    load_before = os.getloadavg()
    workloads: dict[str, Callable[[], object]] = {}
    parameters: dict[str, dict] = {}
    warmups: dict[str, dict] = {}
    names = []
    for method, mode in ((method, mode) for method in methods for mode in modes):
        name = method if len(modes) == 1 else f"{method}[{mode}]"
        names.append(name)
        workloads[name], parameters[name], _, warmup_s = _update_workload(
            method,
            size=size,
            batch=batch,
            length=length,
            horizon=horizon,
            encoder=encoder,
            action_dim=action_dim,
            device=device,
            compile_update=mode,
            cudagraph=cudagraph,
            amp=amp,
            seed=seed,
            model=model,
        )
        warmups[name] = {"warmup_s": warmup_s}
    if reference_matmul:
        workloads[MATMUL] = _matmul_workload(device)
    for name, run in workloads.items():
        for index in range(warmup):
            start = time.perf_counter()
            run()
            if index == 0 and name in warmups:
                warmups[name]["first_update_s"] = time.perf_counter() - start
    samples = {name: {"wall_s": [], "cpu_s": []} for name in workloads}
    for _ in range(rounds):
        for name, run in workloads.items():
            wall, cpu = _timed(run, device)
            samples[name]["wall_s"].append(wall)
            samples[name]["cpu_s"].append(cpu)
    for name, sample in samples.items():
        sample["wall"] = _summary(sample["wall_s"])
        sample["cpu"] = _summary(sample["cpu_s"])
        if name in parameters:
            sample["parameters"] = parameters[name]
            sample.update(warmups[name])
    first = names[0]

    def ratio(numerator: str, denominator: str) -> dict:
        return {
            clock: samples[numerator][clock]["median"] / samples[denominator][clock]["median"]
            for clock in ("wall", "cpu")
        }

    ratios = {f"{name}/{first}": ratio(name, first) for name in names[1:]}
    if reference_matmul:
        ratios[f"{first}/{MATMUL}"] = ratio(first, MATMUL)
    machine = machine_info(device)
    machine["load_average_before"] = list(load_before)
    machine["load_average_after"] = list(os.getloadavg())
    return {
        "benchmark": "learner_update",
        "unit": "s_per_update",
        "settings": {
            "methods": list(methods),
            "size": size,
            "batch": batch,
            "length": length,
            "horizon": horizon,
            "device": str(device),
            "threads": threads,
            "rounds": rounds,
            "warmup": warmup,
            "compile": modes[0] if len(modes) == 1 else modes,
            "cudagraph": cudagraph,
            "amp": amp,
            "amp_resolved": resolve_amp(amp, device),
            "encoder": encoder,
            "action_dim": action_dim,
            "seed": seed,
            "model": dict(model or {}),
        },
        "methods": {name: samples[name] for name in names},
        **({MATMUL: samples[MATMUL]} if reference_matmul else {}),
        "ratios": ratios,
        "machine": machine,
    }


def count_ops(
    methods: Sequence[str] = ("r2dreamer",),
    *,
    size: str = "tiny",
    batch: int = 16,
    length: int = 32,
    horizon: int = 15,
    encoder: str = "reference",
    action_dim: int = 6,
    seed: int = 0,
    amp: str = "none",
) -> dict:
    """Kernels of one eager CPU update per method (:func:`op_count.count_update_ops`).

    Each method's agent runs one unprofiled update first; the second one is
    counted. The count does not depend on the machine or its load (the
    regression check uses it as an exact upper bound).

    Args:
        methods (sequence of str): Method names. Defaults to ``("r2dreamer",)``.
        size, batch, length, horizon, encoder, action_dim, seed, amp: as in :func:`measure`
            (defaults: the "tiny" 16 x 32, horizon 15 update with the reference encoder).

    Returns:
        A JSON-ready dict: ``benchmark`` ``"op_count"``, ``settings`` and
        ``methods[name]`` with ``total``, ``phases`` and ``top_ops``.
    """
    _check_arguments(methods, size, encoder, amp, torch.device("cpu"), 1, 0)
    torch.set_num_threads(1)
    results = {}
    for method in methods:
        update, _, loss_module, _ = _update_workload(
            method,
            size=size,
            batch=batch,
            length=length,
            horizon=horizon,
            encoder=encoder,
            action_dim=action_dim,
            device=torch.device("cpu"),
            compile_update=False,
            cudagraph=False,
            amp=amp,
            seed=seed,
        )
        update()
        results[method] = op_count.count_update_ops(update, loss_module)
    settings = {
        "methods": list(methods),
        "size": size,
        "batch": batch,
        "length": length,
        "horizon": horizon,
        "encoder": encoder,
        "action_dim": action_dim,
        "seed": seed,
        "amp": amp,
    }
    return {"benchmark": "op_count", "unit": "kernels_per_update", "settings": settings, "methods": results}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--methods",
        default="r2dreamer,dreamer",
        help=f"comma-separated method names from {', '.join(method_names())}",
    )
    parser.add_argument("--size", default="12M", choices=sorted(MODEL_SIZES))
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--length", type=int, default=64)
    parser.add_argument("--horizon", type=int, default=15, help="imagination horizon")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=3, help="timed interleaved rounds")
    parser.add_argument("--warmup", type=int, default=1, help="untimed updates per method")
    parser.add_argument(
        "--compile",
        nargs="?",
        const="full",
        default="off",
        help="compile mode(s), comma-separated from off, regional, full (bare --compile: full); "
        "several modes time each method in each, interleaved",
    )
    parser.add_argument("--cudagraph", action="store_true", help="CUDA-graph the update (CUDA only)")
    parser.add_argument("--amp", default="none", choices=AMP_MODES)
    parser.add_argument("--encoder", default="reference", choices=ENCODERS)
    parser.add_argument("--action-dim", type=int, default=6)
    parser.add_argument("--reference-matmul", action="store_true", help="also time a fixed matmul")
    parser.add_argument(
        "--preset",
        default=None,
        help="time a recipe preset's learner (e.g. cpu_demo): its size, encoder, model fields, B x T, horizon, "
        "compile and precision replace --size ... --amp",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="also write the JSON here")
    parser.add_argument(
        "--malloc",
        default="retain",
        choices=MALLOC_MODES,
        help="retain: glibc keeps freed blocks (train.retain_cpu_memory, the Trainer's default); "
        "default: glibc's own mmap/trim thresholds",
    )
    parser.add_argument(
        "--count-ops",
        action="store_true",
        help="count the kernels (leaf aten ops) of one eager CPU update per method and phase instead of timing",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> dict:
    """Parse ``argv``, measure, print the JSON (and write ``--out``); return the result."""
    args = _parser().parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if args.malloc == "retain":
        retain_freed_memory()  # process-wide, before the first large allocation
    if args.count_ops:
        result = count_ops(
            methods,
            size=args.size,
            batch=args.batch,
            length=args.length,
            horizon=args.horizon,
            encoder=args.encoder,
            action_dim=args.action_dim,
            seed=args.seed,
            amp=args.amp,
        )
    else:
        result = _measure_from(args, methods)
    result["malloc"] = args.malloc
    result["command"] = " ".join(["python", "benchmarks/bench_update.py", *(argv or sys.argv[1:])])
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return result


def _measure_from(args: argparse.Namespace, methods: Sequence[str]) -> dict:
    """:func:`measure` with the parsed command line."""
    learner = dict(
        size=args.size,
        batch=args.batch,
        length=args.length,
        horizon=args.horizon,
        compile_update=args.compile.split(",") if "," in args.compile else args.compile,
        amp=args.amp,
        encoder=args.encoder,
        action_dim=args.action_dim,
    )
    if args.preset:
        learner = preset_learner(args.preset)
    return measure(
        methods,
        device=args.device,
        threads=args.threads,
        rounds=args.rounds,
        warmup=args.warmup,
        cudagraph=args.cudagraph,
        reference_matmul=args.reference_matmul,
        seed=args.seed,
        **learner,
    )


if __name__ == "__main__":
    main()
