"""CI check: learner-update speed ratios against ``benchmarks/baseline.json``.

Runs :func:`bench_update.measure` in this process at tiny settings (size
``"tiny"``, batch 8 x 32, horizon 15, one thread, 5 interleaved rounds of
r2dreamer, dreamer and a fixed matmul workload) and compares ratios of median
process-CPU times, never absolute times (the machine is shared and noisy):

- ``dreamer/r2dreamer``: how many times slower Dreamer's update is. A drop below
  ``baseline * (1 - tolerance)`` means R2-Dreamer lost its edge.
- ``r2dreamer/matmul``: R2-Dreamer's update in units of the matmul workload
  timed in the same rounds (normalises the machine speed). A rise above
  ``baseline * (1 + tolerance)`` means the update got slower.

It also times **the main job's learner** (``cpu_demo/matmul``): the ``cpu_demo`` preset's
update as the demo runs it (:func:`bench_update.preset_learner`: its model, encoder, batch,
``train.compile`` and the precision ``train.mixed_precision="auto"`` picks here, with the
Trainer's retained heap), after ``DEMO_SETTINGS["warmup"]`` untimed updates (the first
compiles the regional cells), in units of the same matmul workload.

The unit ratios depend on the CPU (its vector units speed the matmul and the update
differently: a 2-core Intel Xeon with AVX-512 and bf16 reads about 24 where an AVX2-only
AMD EPYC reads about 13-16), and one model name ("AMD EPYC") can name CPUs of either kind,
and one name can also hide cores of one class that time differently (a Zen 1 reads
``cpu_demo/matmul`` 4.3 where a Zen 3 reads 6.2), so ``baseline.json`` keys its
``"machines"`` by :func:`machine_key`: the model name with the x86 family and model, torch's
CPU capability (the vector ISA) and whether the CPU computes bf16 natively (an entry that
recorded no family serves every family of its name and class). On a machine
with an entry every ratio is checked against it (``tolerance``). On any other machine the
machine-independent ``dreamer/r2dreamer`` is checked against the lowest baseline of all
machines, and each unit ratio against the highest baseline of the machines of its class
(the same capability and bf16; failing that, the same capability; failing that, all) times
``UNKNOWN_MACHINE_FACTOR``: loose enough for another CPU of the class. That bound has a blind
spot, which the check prints: a CPU that reads like the class's lowest entry passes any slowdown
up to (highest x factor) / lowest, 2.1x for ``cpu_demo/matmul`` on AVX2 (a Zen 1 reads 4.3, the
bound is 6.0 x 1.5 = 9.0), so only a machine with its own entry is guarded against a 2x slowdown.

It also counts the kernels of one eager tiny update (``bench_update.count_ops``, 16 x 32,
horizon 15, reference encoder) and checks the count against ``baseline.json``'s
``"op_counts"`` as an exact upper bound: a count does not drift with load or CPU, so
any rise is a change of the code (a new op in the hot loop), and a fall is progress
to record with ``--update-baseline``.

It also times the whole training loop once (``bench_train.measure``, the tiny CPU
case: sync collection, one serial pixel env, ``LOOP_ARGS``) and checks its overhead,
the share of the loop's wall time spent neither stepping envs nor updating
(``1 - expected / measured`` with the env-only and learner-only rates timed in the
same run), against ``baseline.json``'s ``"loop"`` ``"max_overhead"``. The bound is
loose (a ratio of wall times on a shared machine, measured once per run: its recorded
values swing by 15 points from run to run, and it is not re-measured by ``--update-baseline``),
so it catches a gross cost added to the loop (a sync per step, a copy of the replay per
update), not drift.

A ratio past its tolerance is measured a second time and counts as regressed only when
that measurement confirms it (each ratio at the less regressed of its two values): on a
shared 2-core VM one measurement can be 35% off for seconds (seen in a CI run, 2026-12-15).

Exit status 1 with one line per regressed ratio or count (name, baseline, measured,
allowed bound); 0 otherwise. ``--update-baseline`` measures ``--repeats`` times
and stores the median of each ratio as this CPU's entry, keeping the others.

Usage:
    python benchmarks/check_regression.py
    python benchmarks/check_regression.py --update-baseline
"""

from __future__ import annotations

import argparse
import datetime
import json
import statistics
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_train  # noqa: E402
import bench_update  # noqa: E402

__all__ = [
    "COUNT_SETTINGS",
    "DEMO_PRESET",
    "DEMO_RATIO",
    "DEMO_SETTINGS",
    "LOOP_ARGS",
    "MACHINE_INDEPENDENT",
    "REGRESSES_WHEN",
    "SETTINGS",
    "UNKNOWN_MACHINE_FACTOR",
    "baseline_for",
    "find_count_regressions",
    "find_loop_regression",
    "find_regressions",
    "machine_key",
    "measure_demo",
    "measure_loop",
    "measured_ratios",
    "main",
]

#: Keyword arguments of ``bench_update.measure`` for the check (a few seconds per round).
SETTINGS = {
    "methods": ("r2dreamer", "dreamer"),
    "size": "tiny",
    "batch": 8,
    "length": 32,
    "horizon": 15,
    "threads": 1,
    "rounds": 5,
    "warmup": 1,
    "reference_matmul": True,
}
#: Keyword arguments of ``bench_update.count_ops`` for the kernel-count bound.
COUNT_SETTINGS = {"methods": ("r2dreamer",), "size": "tiny", "batch": 16, "length": 32, "horizon": 15}
#: ``bench_train.py`` arguments of the loop-overhead check (about a minute on 2 cores).
LOOP_ARGS = ["--frames", "300", "--cases", "sync:serial:1"]
#: The preset whose learner is the main job's (``scripts/demo.sh``).
DEMO_PRESET = "cpu_demo"
#: The main job's learner update in units of the matmul workload timed in the same rounds.
DEMO_RATIO = f"{DEMO_PRESET}/{bench_update.MATMUL}"
#: ``bench_update.measure`` settings of the demo case, besides the preset's learner; the first untimed
#: update compiles the regional cells (about 40-75 s cold on a 2-core CPU).
DEMO_SETTINGS = {"methods": ("r2dreamer",), "threads": 1, "rounds": 4, "warmup": 2, "reference_matmul": True}
#: Ratio name -> the direction that is a regression.
REGRESSES_WHEN = {
    "dreamer/r2dreamer": "lower",
    f"r2dreamer/{bench_update.MATMUL}": "higher",
    DEMO_RATIO: "higher",
}
#: Ratios that hold across CPU models (checked on a CPU without a baseline of its own).
MACHINE_INDEPENDENT = ("dreamer/r2dreamer",)
#: On a machine without an entry, a unit ratio may reach this many times the highest of its class.
UNKNOWN_MACHINE_FACTOR = 1.5
#: Which clock the ratios use: process CPU time varies less than wall time when
#: other processes share the cores.
CLOCK = "cpu"
_DEFAULT_TOLERANCE = 0.25
_DEFAULT_BASELINE = Path(__file__).resolve().parent / "baseline.json"


def measured_ratios(result: Mapping) -> dict[str, float]:
    """The checked ratios (``CLOCK`` medians) of a ``bench_update.measure`` result of ``SETTINGS``."""
    return {name: result["ratios"][name][CLOCK] for name in REGRESSES_WHEN if name in result["ratios"]}


def machine_key(machine: Mapping) -> str:
    """The ``baseline.json`` key of a machine: model name (and x86 family and model), vector ISA, native bf16.

    Args:
        machine (mapping): ``bench_update.machine_info``: ``cpu_model``, ``cpu_capability``,
            ``native_bf16`` and, where ``/proc/cpuinfo`` gives it, ``cpu_family_model``
            (``"family 25 model 1"``: a VM's "AMD EPYC" can be a Zen 1 or a Zen 3, whose
            unit ratios differ by 1.4x).

    Examples:
        >>> machine_key({"cpu_model": "AMD EPYC", "cpu_family_model": "family 25 model 1",
        ...              "cpu_capability": "AVX2", "native_bf16": False})
        'AMD EPYC (family 25 model 1) | AVX2 | native bf16 no'
        >>> machine_key({"cpu_model": "AMD EPYC", "cpu_capability": "AVX2", "native_bf16": False})
        'AMD EPYC | AVX2 | native bf16 no'
    """
    bf16 = "yes" if machine["native_bf16"] else "no"
    family = machine.get("cpu_family_model")
    name = f"{machine['cpu_model']} ({family})" if family else machine["cpu_model"]
    return f"{name} | {machine['cpu_capability']} | native bf16 {bf16}"


def _own_entry(machines: Mapping, machine: Mapping) -> str | None:
    """``machine``'s key in ``machines``: its own, or an entry that recorded no family for its name and class."""
    key = machine_key(machine)
    if key in machines:
        return key
    legacy = machine_key({**machine, "cpu_family_model": None})
    if legacy in machines and not machines[legacy]["measured_on"].get("cpu_family_model"):
        return legacy
    return None


def find_regressions(measured: Mapping[str, float], baseline: Mapping) -> list[str]:
    """One message per ratio of ``baseline["ratios"]`` that regressed past its tolerance.

    Args:
        measured (mapping of str to float): Ratio name -> measured value.
        baseline (mapping): ``{"ratios": {name: value}, "tolerance": float}``, optionally
            ``"tolerances": {name: float}`` for ratios with their own.

    Returns:
        Messages naming the ratio, the baseline, the measured value and the bound;
        empty when nothing regressed.

    Raises:
        ValueError: A baseline ratio this check does not know, or one not measured.
    """
    messages = []
    for name, expected in baseline["ratios"].items():
        tolerance = baseline.get("tolerances", {}).get(name, baseline["tolerance"])
        if name not in REGRESSES_WHEN:
            raise ValueError(f"baseline ratio {name!r} is unknown; expected names from {sorted(REGRESSES_WHEN)}.")
        if name not in measured:
            raise ValueError(f"baseline ratio {name!r} was not measured; measured {sorted(measured)}.")
        value = measured[name]
        if REGRESSES_WHEN[name] == "lower":
            bound = expected * (1 - tolerance)
            regressed, relation = value < bound, "below"
        else:
            bound = expected * (1 + tolerance)
            regressed, relation = value > bound, "above"
        if regressed:
            messages.append(
                f"REGRESSION {name}: measured {value:.3f}, baseline {expected:.3f}, "
                f"{relation} the allowed {bound:.3f} (tolerance {tolerance:.0%}, {CLOCK} time)."
            )
    return messages


def find_count_regressions(measured: Mapping[str, int], bounds: Mapping[str, int]) -> list[str]:
    """One message per method whose kernel count rose above its bound.

    Args:
        measured (mapping of str to int): Method -> kernels of one update.
        bounds (mapping of str to int): Method -> the committed count (an exact upper bound).

    Returns:
        Messages naming the method, the count and the bound; empty when none rose.

    Raises:
        ValueError: A bound for a method that was not counted.

    Examples:
        >>> find_count_regressions({"r2dreamer": 12000}, {"r2dreamer": 12204})
        []
        >>> find_count_regressions({"r2dreamer": 12210}, {"r2dreamer": 12204})
        ['REGRESSION kernels per update (r2dreamer): 12210, above the bound 12204 (+6).']
    """
    messages = []
    for method, bound in bounds.items():
        if method not in measured:
            raise ValueError(f"op-count bound for {method!r} was not counted; counted {sorted(measured)}.")
        if measured[method] > bound:
            messages.append(
                f"REGRESSION kernels per update ({method}): {measured[method]}, above the bound {bound} "
                f"(+{measured[method] - bound})."
            )
    return messages


def _class_of(machines: Mapping, machine: Mapping) -> tuple[list[dict], str]:
    """The entries of ``machine``'s class: same capability and bf16, else same capability, else all."""
    entries = list(machines.values())
    same_isa = [e for e in entries if e["measured_on"].get("cpu_capability") == machine["cpu_capability"]]
    same = [e for e in same_isa if e["measured_on"].get("native_bf16") == machine["native_bf16"]]
    if same:
        return same, f"{machine['cpu_capability']}, native bf16 {'yes' if machine['native_bf16'] else 'no'}"
    if same_isa:
        return same_isa, machine["cpu_capability"]
    return entries, "any"


def baseline_for(baseline: Mapping, machine: Mapping) -> tuple[dict, str | None]:
    """The ratios to check on ``machine``: its own entry, or class-wide bounds.

    Args:
        baseline (mapping): ``baseline.json``: ``{"tolerance", "machines": {machine key:
            {"ratios": {name: value}, "measured_on": {..., "cpu_capability", "native_bf16"}}}}``.
        machine (mapping): This machine (``bench_update.machine_info``, see :func:`machine_key`).

    Returns:
        ``({"ratios", "tolerance", "tolerances"}, note)``: ``note`` is ``None`` when the
        machine has an entry, else a line saying how it is checked and how to add it.

    Examples:
        >>> def entry(isa, bf16, ratios):
        ...     return {"ratios": ratios, "measured_on": {"cpu_capability": isa, "native_bf16": bf16}}
        >>> baseline = {"tolerance": 0.25, "machines": {
        ...     "A | AVX2 | native bf16 no": entry("AVX2", False, {"dreamer/r2dreamer": 1.4, "r2dreamer/matmul": 13.0}),
        ...     "B | AVX512 | native bf16 yes": entry(
        ...         "AVX512", True, {"dreamer/r2dreamer": 1.3, "r2dreamer/matmul": 24.0})}}
        >>> own, note = baseline_for(baseline, {"cpu_model": "B", "cpu_capability": "AVX512", "native_bf16": True})
        >>> own["ratios"]["r2dreamer/matmul"], note
        (24.0, None)
        >>> other = {"cpu_model": "C", "cpu_capability": "AVX2", "native_bf16": False}
        >>> checked, note = baseline_for(baseline, other)
        >>> checked["ratios"], checked["tolerances"]["r2dreamer/matmul"]
        ({'dreamer/r2dreamer': 1.3, 'r2dreamer/matmul': 13.0}, 0.5)
        >>> note.split(":")[0]
        "no baseline for 'C | AVX2 | native bf16 no'"
    """
    machines, key = baseline["machines"], machine_key(machine)
    own = _own_entry(machines, machine)
    if own is not None:
        return {"ratios": machines[own]["ratios"], "tolerance": baseline["tolerance"]}, None
    # The lowest of the machines': a drop below every known machine's bound is a regression anywhere.
    ratios = {
        name: min(entry["ratios"][name] for entry in machines.values() if name in entry["ratios"])
        for name in MACHINE_INDEPENDENT
        if any(name in entry["ratios"] for entry in machines.values())
    }
    # A unit ratio: the highest of the class, times a generous factor (a uniform 2x slowdown still shows).
    entries, found = _class_of(machines, machine)
    units = [name for name in REGRESSES_WHEN if name not in MACHINE_INDEPENDENT]
    for name in units:
        values = [entry["ratios"][name] for entry in entries if name in entry["ratios"]]
        if values:
            ratios[name] = max(values)
    tolerances = {name: UNKNOWN_MACHINE_FACTOR - 1 for name in units if name in ratios}
    unchecked = sorted(set(REGRESSES_WHEN) - set(ratios))
    # The blind spot of a class-wide bound: a CPU that reads like the class's lowest entry
    # passes a slowdown of up to (highest x factor) / lowest.
    blind = {
        name: ratios[name] * UNKNOWN_MACHINE_FACTOR / min(values)
        for name in units
        if name in ratios
        for values in [[entry["ratios"][name] for entry in entries if name in entry["ratios"]]]
    }
    note = (
        f"no baseline for {key!r}: unit ratios checked against the highest of class {found!r} "
        f"x {UNKNOWN_MACHINE_FACTOR}"
        + (f", {', '.join(unchecked)} not checked" if unchecked else "")
        + "; on a CPU that reads like the class's lowest entry this misses a slowdown of up to "
        + ", ".join(f"{factor:.1f}x ({name})" for name, factor in blind.items())
        + f" (known: {sorted(machines)}; add this machine with --update-baseline on an idle machine)."
    )
    return {"ratios": ratios, "tolerance": baseline["tolerance"], "tolerances": tolerances}, note


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, default=_DEFAULT_BASELINE, help="baseline JSON file")
    parser.add_argument("--update-baseline", action="store_true", help="measure and rewrite the baseline")
    parser.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="with --update-baseline: measurements whose median is stored",
    )
    parser.add_argument("--tolerance", type=float, default=None, help="with --update-baseline (default 0.25)")
    parser.add_argument("--rounds", type=int, default=SETTINGS["rounds"])
    return parser


def _measure(measure: Callable[..., dict], rounds: int) -> tuple[dict, dict[str, float]]:
    start = time.perf_counter()
    result = measure(**{**SETTINGS, "rounds": rounds})
    measured = measured_ratios(result)
    summary = ", ".join(f"{name} = {value:.3f}" for name, value in measured.items())
    print(f"learner-update ratios ({CLOCK} time, {time.perf_counter() - start:.0f} s): {summary}")
    return result, measured


def measure_demo(
    measure: Callable[..., dict] = bench_update.measure, learner: Mapping | None = None
) -> tuple[dict, dict[str, float]]:
    """The main job's learner (``DEMO_PRESET``'s, :func:`bench_update.preset_learner`) in matmul units.

    Args:
        measure (callable, optional): ``bench_update.measure`` or a stand-in.
        learner (mapping, optional): The learner's ``measure`` settings. Defaults to the preset's.

    Returns:
        ``(result, {DEMO_RATIO: value})``, one line printed.
    """
    start = time.perf_counter()
    learner = dict(bench_update.preset_learner(DEMO_PRESET) if learner is None else learner)
    result = measure(**DEMO_SETTINGS, **learner)
    value = result["ratios"][f"r2dreamer/{bench_update.MATMUL}"][CLOCK]
    update = result["methods"]["r2dreamer"]
    print(
        f"{DEMO_PRESET} learner ({learner.get('compile_update', 'off')} compile, "
        f"{result['settings'].get('amp_resolved', 'none')}, "
        f"{time.perf_counter() - start:.0f} s): {DEMO_RATIO} = {value:.3f} "
        f"({update[CLOCK]['median']:.3f} s per update, first {update.get('first_update_s', 0):.0f} s)"
    )
    return result, {DEMO_RATIO: value}


def _count(count_ops: Callable[..., dict]) -> dict[str, int]:
    start = time.perf_counter()
    result = count_ops(**COUNT_SETTINGS)
    counts = {method: entry["total"] for method, entry in result["methods"].items()}
    summary = ", ".join(f"{method} = {count}" for method, count in counts.items())
    print(f"kernels per eager tiny update ({time.perf_counter() - start:.0f} s): {summary}")
    return counts


def measure_loop() -> dict:
    """``bench_train``'s tiny CPU case (``LOOP_ARGS``): its result dict, one line printed."""
    args = bench_train._parser().parse_args(LOOP_ARGS)
    return bench_train.measure(args, bench_train.parse_cases(args.cases)[0])


def find_loop_regression(result: dict, bound: float) -> list[str]:
    """A message when the loop's overhead is above ``bound``; empty otherwise.

    Examples:
        >>> find_loop_regression({"case": "sync:serial:1", "overhead": 0.12}, 0.4)
        []
        >>> find_loop_regression({"case": "sync:serial:1", "overhead": 0.52}, 0.4)
        ['REGRESSION training-loop overhead (sync:serial:1): 52.0% of wall time, above the bound 40.0%.']
    """
    if result["overhead"] <= bound:
        return []
    return [
        f"REGRESSION training-loop overhead ({result['case']}): {result['overhead']:.1%} of wall time, "
        f"above the bound {bound:.1%}."
    ]


def _write_baseline(
    args: argparse.Namespace,
    measure: Callable[..., dict],
    count_ops: Callable[..., dict],
    demo_learner: Mapping | None,
) -> None:
    """Store the median of ``args.repeats`` measurements (one run may sit at the edge)."""
    runs = []
    for _ in range(args.repeats):
        result, ratios = _measure(measure, args.rounds)
        runs.append((result, {**ratios, **measure_demo(measure, demo_learner)[1]}))
    previous = json.loads(args.baseline.read_text()) if args.baseline.exists() else {}
    tolerance = args.tolerance if args.tolerance is not None else previous.get("tolerance", _DEFAULT_TOLERANCE)
    result = runs[-1][0]
    key = machine_key(result["machine"])
    machines = dict(previous.get("machines", {}))
    machines[key] = {
        "ratios": {name: statistics.median(run[1][name] for run in runs) for name in REGRESSES_WHEN},
        "measured_on": {
            **result["machine"],
            "date": datetime.date.today().isoformat(),
            "runs": [run[1] for run in runs],
        },
    }
    baseline = {
        "tolerance": tolerance,
        "clock": CLOCK,
        "settings": result["settings"],
        "machines": machines,
        "op_counts": {
            "settings": {**COUNT_SETTINGS, "methods": list(COUNT_SETTINGS["methods"])},
            "bounds": _count(count_ops),
        },
    }
    if "loop" in previous:  # a hand-set bound: kept
        baseline["loop"] = previous["loop"]
    args.baseline.write_text(json.dumps(baseline, indent=2) + "\n")
    print(f"wrote the entry for {key!r} in {args.baseline}")


def main(
    argv: Sequence[str] | None = None,
    measure: Callable[..., dict] = bench_update.measure,
    count_ops: Callable[..., dict] = bench_update.count_ops,
    loop: Callable[[], dict] = measure_loop,
    demo_learner: Mapping | None = None,
) -> int:
    """Measure with ``measure(**SETTINGS)``, the demo's learner (:func:`measure_demo`), ``count_ops(**COUNT_SETTINGS)``
    and ``loop()``; check or rewrite the baseline. ``demo_learner`` replaces the preset's learner settings."""
    args = _parser().parse_args(argv)
    if args.update_baseline:
        _write_baseline(args, measure, count_ops, demo_learner)
        return 0
    if not args.baseline.exists():
        print(
            f"baseline {args.baseline} does not exist; create it with --update-baseline.",
            file=sys.stderr,
        )
        return 1
    baseline = json.loads(args.baseline.read_text())
    result, measured = _measure(measure, args.rounds)
    measured.update(measure_demo(measure, demo_learner)[1])
    checked, note = baseline_for(baseline, result["machine"])
    if note:
        print(note)
    messages = find_regressions(measured, checked)
    if messages:
        # A shared machine can slow one measurement down for seconds: a regression counts only when a
        # second measurement confirms it (each ratio at its less regressed value of the two).
        print("a ratio regressed; measuring again to confirm")
        _, again = _measure(measure, args.rounds)
        if DEMO_RATIO in checked["ratios"]:
            again.update(measure_demo(measure, demo_learner)[1])
        measured = {
            name: (max if REGRESSES_WHEN.get(name) == "lower" else min)(value, again.get(name, value))
            for name, value in measured.items()
        }
        messages = find_regressions(measured, checked)
    if "op_counts" in baseline:
        messages += find_count_regressions(_count(count_ops), baseline["op_counts"]["bounds"])
    if "loop" in baseline:
        start = time.perf_counter()
        result = loop()
        print(
            f"training-loop overhead ({result['case']}, {time.perf_counter() - start:.0f} s): "
            f"{result['overhead']:.1%} (efficiency {result['efficiency']:.3f})"
        )
        messages += find_loop_regression(result, baseline["loop"]["max_overhead"])
    for message in messages:
        print(message, file=sys.stderr)
    if messages:
        print(
            f"learner-update benchmark regressed against {args.baseline} "
            "(rerun with --update-baseline if the change is intended).",
            file=sys.stderr,
        )
        return 1
    print(
        f"no regression against {args.baseline} ({', '.join(sorted(checked['ratios']))}; "
        f"tolerance {baseline['tolerance']:.0%}"
        + ("; kernel counts" if "op_counts" in baseline else "")
        + ("; loop overhead" if "loop" in baseline else "")
        + ")."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
