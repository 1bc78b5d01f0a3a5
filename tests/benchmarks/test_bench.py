from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import bench_update  # noqa: E402
import check_regression  # noqa: E402


def _timing(median: float) -> dict:
    summary = dict.fromkeys(("median", "min", "max"), median)
    return {"wall_s": [median], "cpu_s": [median], "wall": summary, "cpu": summary}


def _fake_measure(r2dreamer: float, dreamer: float, matmul: float):
    """A ``measure`` stand-in that returns fixed medians (no timing: deterministic)."""

    def measure(**settings) -> dict:
        times = {"r2dreamer": r2dreamer, "dreamer": dreamer, bench_update.MATMUL: matmul}
        return {
            "settings": settings,
            "methods": {m: _timing(times[m]) for m in ("r2dreamer", "dreamer")},
            bench_update.MATMUL: _timing(matmul),
            "ratios": {
                "dreamer/r2dreamer": dict.fromkeys(("wall", "cpu"), dreamer / r2dreamer),
                "r2dreamer/matmul": dict.fromkeys(("wall", "cpu"), r2dreamer / matmul),
            },
            "machine": {"cpu_model": "fake"},
        }

    return measure


def _write_baseline(path: Path, ratios: dict, tolerance: float = 0.25, cpu_model: str = "fake") -> Path:
    entry = {"ratios": ratios, "measured_on": {}}
    path.write_text(json.dumps({"tolerance": tolerance, "machines": {cpu_model: entry}}))
    return path


class TestMeasure:
    def test_json_structure(self):
        result = bench_update.measure(
            ("r2dreamer", "dreamer"),
            size="tiny",
            batch=2,
            length=4,
            horizon=2,
            rounds=1,
            warmup=0,
            reference_matmul=True,
        )
        json.dumps(result)
        assert set(result["methods"]) == {"r2dreamer", "dreamer"}
        for timing in (*result["methods"].values(), result[bench_update.MATMUL]):
            assert len(timing["wall_s"]) == len(timing["cpu_s"]) == 1
            for clock in ("wall", "cpu"):
                assert timing[clock]["min"] <= timing[clock]["median"] <= timing[clock]["max"]
        assert result["methods"]["r2dreamer"]["parameters"]["projector"] > 0
        assert "decoder" in result["methods"]["dreamer"]["parameters"]
        ratio = result["ratios"]["dreamer/r2dreamer"]["wall"]
        medians = {m: t["wall"]["median"] for m, t in result["methods"].items()}
        assert ratio == pytest.approx(medians["dreamer"] / medians["r2dreamer"])
        assert set(result["ratios"]) == {"dreamer/r2dreamer", "r2dreamer/matmul"}
        assert result["machine"]["torch_threads"] == 1
        assert len(result["machine"]["load_average_after"]) == 3

    def test_bf16_on_cpu_runs(self):
        result = bench_update.measure(
            ("r2dreamer",), size="tiny", batch=2, length=4, horizon=2, rounds=1, warmup=0, amp="bf16"
        )
        assert result["methods"]["r2dreamer"]["cpu"]["median"] > 0

    def test_baselines(self):
        result = bench_update.measure(
            ("r2dreamer", "infonce", "dreamerpro"), size="tiny", batch=2, length=4, horizon=2, rounds=1, warmup=0
        )
        assert set(result["ratios"]) == {"infonce/r2dreamer", "dreamerpro/r2dreamer"}
        assert result["methods"]["infonce"]["parameters"]["projector"] > 0
        assert result["methods"]["dreamerpro"]["parameters"]["prototype_heads"] > 0

    def test_unknown_method_raises(self):
        with pytest.raises(ValueError, match="methods must be distinct names"):
            bench_update.measure(("r2dreamer", "planet"), size="tiny")


class TestCheckRegression:
    def test_flags_impossible_ratio(self, tmp_path, capsys):
        baseline = _write_baseline(tmp_path / "baseline.json", {"dreamer/r2dreamer": 100.0})
        status = check_regression.main(
            ["--baseline", str(baseline)], measure=_fake_measure(1.0, 1.5, 0.5)
        )
        assert status == 1
        error = capsys.readouterr().err
        assert (
            "dreamer/r2dreamer" in error
            and "baseline 100.000" in error
            and "measured 1.500" in error
        )

    def test_slower_update_regresses_against_matmul(self, tmp_path, capsys):
        baseline = _write_baseline(tmp_path / "baseline.json", {"r2dreamer/matmul": 2.0})
        # 2.6 > 2.0 * 1.25
        status = check_regression.main(
            ["--baseline", str(baseline)], measure=_fake_measure(1.3, 2.0, 0.5)
        )
        assert status == 1
        assert "r2dreamer/matmul: measured 2.600, baseline 2.000" in capsys.readouterr().err

    def test_within_tolerance_passes(self, tmp_path):
        ratios = {"dreamer/r2dreamer": 1.6, "r2dreamer/matmul": 2.0}
        baseline = _write_baseline(tmp_path / "baseline.json", ratios)
        # 1.25 > 1.6 * 0.75 and 2.4 < 2.0 * 1.25
        assert (
            check_regression.main(
                ["--baseline", str(baseline)], measure=_fake_measure(1.2, 1.5, 0.5)
            )
            == 0
        )

    def test_update_baseline_round_trip(self, tmp_path):
        path = tmp_path / "baseline.json"
        assert (
            check_regression.main(
                ["--baseline", str(path), "--update-baseline"], measure=_fake_measure(1.0, 1.6, 0.5)
            )
            == 0
        )
        written = json.loads(path.read_text())
        entry = written["machines"]["fake"]
        assert entry["ratios"] == pytest.approx({"dreamer/r2dreamer": 1.6, "r2dreamer/matmul": 2.0})
        assert written["tolerance"] == 0.25 and entry["measured_on"]["cpu_model"] == "fake"
        assert len(entry["measured_on"]["runs"]) == 3
        assert (
            check_regression.main(["--baseline", str(path)], measure=_fake_measure(1.0, 1.6, 0.5))
            == 0
        )

    def test_update_baseline_keeps_the_other_machines(self, tmp_path):
        path = _write_baseline(tmp_path / "baseline.json", {"dreamer/r2dreamer": 1.4}, cpu_model="other")
        check_regression.main(["--baseline", str(path), "--update-baseline"], measure=_fake_measure(1.0, 1.6, 0.5))
        assert set(json.loads(path.read_text())["machines"]) == {"other", "fake"}

    def test_another_cpu_checks_only_the_machine_independent_ratio(self, tmp_path, capsys):
        # This CPU ("fake") has no entry: r2dreamer/matmul (4.0, far above 2.0) is reported, not
        # checked; dreamer/r2dreamer is checked against the lowest known machine's.
        path = tmp_path / "baseline.json"
        path.write_text(json.dumps({"tolerance": 0.25, "machines": {
            "A": {"ratios": {"dreamer/r2dreamer": 1.5, "r2dreamer/matmul": 2.0}},
            "B": {"ratios": {"dreamer/r2dreamer": 1.4, "r2dreamer/matmul": 3.0}},
        }}))
        assert check_regression.main(["--baseline", str(path)], measure=_fake_measure(1.0, 1.1, 0.25)) == 0
        assert "no baseline for CPU 'fake': r2dreamer/matmul reported, not checked" in capsys.readouterr().out
        # 1.0 < 1.4 * 0.75: a regression on any machine
        assert check_regression.main(["--baseline", str(path)], measure=_fake_measure(1.0, 1.0, 0.25)) == 1
        assert "REGRESSION dreamer/r2dreamer: measured 1.000, baseline 1.400" in capsys.readouterr().err

    def test_the_committed_baseline_has_the_ci_machine(self):
        committed = json.loads((Path(check_regression.__file__).parent / "baseline.json").read_text())
        assert "AMD EPYC" in committed["machines"]
        for entry in committed["machines"].values():
            assert set(entry["ratios"]) == set(check_regression.REGRESSES_WHEN)

    def test_unknown_baseline_ratio_raises(self):
        with pytest.raises(ValueError, match="baseline ratio 'planet/r2dreamer' is unknown"):
            check_regression.find_regressions(
                {}, {"ratios": {"planet/r2dreamer": 1.0}, "tolerance": 0.25}
            )
