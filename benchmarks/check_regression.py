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

Exit status 1 with one line per regressed ratio (name, baseline, measured,
allowed bound); 0 otherwise. ``--update-baseline`` measures ``--repeats`` times
and stores the median of each ratio.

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

import bench_update  # noqa: E402

__all__ = ["REGRESSES_WHEN", "SETTINGS", "find_regressions", "measured_ratios", "main"]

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
#: Ratio name -> the direction that is a regression.
REGRESSES_WHEN = {"dreamer/r2dreamer": "lower", f"r2dreamer/{bench_update.MATMUL}": "higher"}
#: Which clock the ratios use: process CPU time varies less than wall time when
#: other processes share the cores.
CLOCK = "cpu"
_DEFAULT_TOLERANCE = 0.25
_DEFAULT_BASELINE = Path(__file__).resolve().parent / "baseline.json"


def measured_ratios(result: Mapping) -> dict[str, float]:
    """The checked ratios (``CLOCK`` medians) of a ``bench_update.measure`` result."""
    return {name: result["ratios"][name][CLOCK] for name in REGRESSES_WHEN}


def find_regressions(measured: Mapping[str, float], baseline: Mapping) -> list[str]:
    """One message per ratio of ``baseline["ratios"]`` that regressed past its tolerance.

    Args:
        measured (mapping of str to float): Ratio name -> measured value.
        baseline (mapping): ``{"ratios": {name: value}, "tolerance": float}``.

    Returns:
        Messages naming the ratio, the baseline, the measured value and the bound;
        empty when nothing regressed.

    Raises:
        ValueError: A baseline ratio this check does not know, or one not measured.
    """
    tolerance = baseline["tolerance"]
    messages = []
    for name, expected in baseline["ratios"].items():
        if name not in REGRESSES_WHEN:
            raise ValueError(
                f"baseline ratio {name!r} is unknown; expected names from {sorted(REGRESSES_WHEN)}."
            )
        if name not in measured:
            raise ValueError(
                f"baseline ratio {name!r} was not measured; measured {sorted(measured)}."
            )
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


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--baseline", type=Path, default=_DEFAULT_BASELINE, help="baseline JSON file"
    )
    parser.add_argument(
        "--update-baseline", action="store_true", help="measure and rewrite the baseline"
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="with --update-baseline: measurements whose median is stored",
    )
    parser.add_argument(
        "--tolerance", type=float, default=None, help="with --update-baseline (default 0.25)"
    )
    parser.add_argument("--rounds", type=int, default=SETTINGS["rounds"])
    return parser


def _measure(measure: Callable[..., dict], rounds: int) -> tuple[dict, dict[str, float]]:
    start = time.perf_counter()
    result = measure(**{**SETTINGS, "rounds": rounds})
    measured = measured_ratios(result)
    summary = ", ".join(f"{name} = {value:.3f}" for name, value in measured.items())
    print(f"learner-update ratios ({CLOCK} time, {time.perf_counter() - start:.0f} s): {summary}")
    return result, measured


def _write_baseline(args: argparse.Namespace, measure: Callable[..., dict]) -> None:
    """Store the median of ``args.repeats`` measurements (one run may sit at the edge)."""
    runs = [_measure(measure, args.rounds) for _ in range(args.repeats)]
    previous = json.loads(args.baseline.read_text()) if args.baseline.exists() else {}
    tolerance = (
        args.tolerance
        if args.tolerance is not None
        else previous.get("tolerance", _DEFAULT_TOLERANCE)
    )
    result = runs[-1][0]
    baseline = {
        "ratios": {
            name: statistics.median(run[1][name] for run in runs) for name in REGRESSES_WHEN
        },
        "tolerance": tolerance,
        "clock": CLOCK,
        "settings": result["settings"],
        "measured_on": {
            **result["machine"],
            "date": datetime.date.today().isoformat(),
            "runs": [run[1] for run in runs],
        },
    }
    args.baseline.write_text(json.dumps(baseline, indent=2) + "\n")
    print(f"wrote {args.baseline}")


def main(
    argv: Sequence[str] | None = None, measure: Callable[..., dict] = bench_update.measure
) -> int:
    """Measure with ``measure(**SETTINGS)``; check or rewrite the baseline; return the status."""
    args = _parser().parse_args(argv)
    if args.update_baseline:
        _write_baseline(args, measure)
        return 0
    if not args.baseline.exists():
        print(
            f"baseline {args.baseline} does not exist; create it with --update-baseline.",
            file=sys.stderr,
        )
        return 1
    baseline = json.loads(args.baseline.read_text())
    messages = find_regressions(_measure(measure, args.rounds)[1], baseline)
    for message in messages:
        print(message, file=sys.stderr)
    if messages:
        print(
            f"learner-update benchmark regressed against {args.baseline} "
            "(rerun with --update-baseline if the change is intended).",
            file=sys.stderr,
        )
        return 1
    print(f"no regression against {args.baseline} (tolerance {baseline['tolerance']:.0%}).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
