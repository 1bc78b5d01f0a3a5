from __future__ import annotations

import json
import platform
import re
import sys
from functools import partial
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import torch  # noqa: E402

import bench_train  # noqa: E402
import bench_update  # noqa: E402
import check_regression  # noqa: E402
import op_count  # noqa: E402

#: The machine every fake measurement reports, and its baseline key.
FAKE_MACHINE = {"cpu_model": "fake", "cpu_capability": "AVX2", "native_bf16": False}
FAKE_KEY = "fake | AVX2 | native bf16 no"
#: The demo case's learner settings in these tests (no preset composed, no env built).
NO_PRESET: dict = {}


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
            "machine": dict(FAKE_MACHINE),
        }

    return measure


def _fake_count(total: int):
    """A ``count_ops`` stand-in with a fixed count."""

    def count_ops(**settings) -> dict:
        return {"settings": settings, "methods": {"r2dreamer": {"total": total}}}

    return count_ops


def _write_baseline(
    path: Path, ratios: dict, tolerance: float = 0.25, key: str = FAKE_KEY, machine: dict = FAKE_MACHINE
) -> Path:
    entry = {"ratios": ratios, "measured_on": dict(machine)}
    path.write_text(json.dumps({"tolerance": tolerance, "machines": {key: entry}}))
    return path


def _main(argv, **kwargs) -> int:
    """``check_regression.main`` with the demo case on fixed settings (fakes measure it)."""
    return check_regression.main(argv, demo_learner=NO_PRESET, **kwargs)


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

    @pytest.mark.filterwarnings("ignore:The .grad attribute of a Tensor that is not a leaf:UserWarning")
    def test_compile_modes_interleaved(self, monkeypatch):
        import torchrl_r2.agent as agent_module

        real = agent_module.compile_cells  # Dynamo's capture without Inductor's minutes of C++ compile
        monkeypatch.setattr(agent_module, "compile_cells", lambda m, **o: real(m, backend="aot_eager", **o))
        result = bench_update.measure(
            ("r2dreamer",),
            size="tiny",
            batch=2,
            length=4,
            horizon=2,
            rounds=1,
            warmup=1,
            compile_update=["off", "regional"],
        )
        assert list(result["methods"]) == ["r2dreamer[off]", "r2dreamer[regional]"]
        assert set(result["ratios"]) == {"r2dreamer[regional]/r2dreamer[off]"}
        assert result["settings"]["compile"] == ["off", "regional"]
        for timing in result["methods"].values():
            assert timing["warmup_s"] == 0.0 and timing["first_update_s"] > 0
        parse = bench_update._parser().parse_args
        assert (parse(["--compile"]).compile, parse([]).compile) == ("full", "off")
        with pytest.raises(ValueError, match="distinct modes"):
            bench_update.measure(("r2dreamer",), size="tiny", compile_update=["off", False])
        with pytest.raises(ValueError, match="compile_update must be one of"):
            bench_update.measure(("r2dreamer",), size="tiny", compile_update="cells")

    def test_unknown_method_raises(self):
        with pytest.raises(ValueError, match="methods must be distinct names"):
            bench_update.measure(("r2dreamer", "planet"), size="tiny")


class TestCheckRegression:
    def test_flags_impossible_ratio(self, tmp_path, capsys):
        baseline = _write_baseline(tmp_path / "baseline.json", {"dreamer/r2dreamer": 100.0})
        status = _main(["--baseline", str(baseline)], measure=_fake_measure(1.0, 1.5, 0.5))
        assert status == 1
        error = capsys.readouterr().err
        assert "dreamer/r2dreamer" in error and "baseline 100.000" in error and "measured 1.500" in error

    def test_slower_update_regresses_against_matmul(self, tmp_path, capsys):
        baseline = _write_baseline(tmp_path / "baseline.json", {"r2dreamer/matmul": 2.0})
        # 2.6 > 2.0 * 1.25
        status = _main(["--baseline", str(baseline)], measure=_fake_measure(1.3, 2.0, 0.5))
        assert status == 1
        assert "r2dreamer/matmul: measured 2.600, baseline 2.000" in capsys.readouterr().err

    def test_one_slow_measurement_is_not_a_regression(self, tmp_path, capsys):
        baseline = _write_baseline(tmp_path / "baseline.json", {"r2dreamer/matmul": 2.0})
        slow, normal = _fake_measure(1.3, 2.0, 0.5), _fake_measure(1.0, 2.0, 0.5)
        calls = []

        def measure(**settings):
            calls.append(settings)
            return (slow if len(calls) == 1 else normal)(**settings)

        # 2.6 regresses, the confirming 2.0 does not: the less regressed value counts
        status = _main(["--baseline", str(baseline)], measure=measure)
        # the check's ratios, the demo case, then the check's ratios again (the demo has no baseline here)
        assert (status, len(calls)) == (0, 3)
        assert calls[1]["methods"] == ("r2dreamer",) and calls[1]["reference_matmul"]
        assert "measuring again to confirm" in capsys.readouterr().out

    def test_within_tolerance_passes(self, tmp_path):
        ratios = {"dreamer/r2dreamer": 1.6, "r2dreamer/matmul": 2.0}
        baseline = _write_baseline(tmp_path / "baseline.json", ratios)
        # 1.25 > 1.6 * 0.75 and 2.4 < 2.0 * 1.25
        assert _main(["--baseline", str(baseline)], measure=_fake_measure(1.2, 1.5, 0.5)) == 0

    def test_update_baseline_round_trip(self, tmp_path):
        path = tmp_path / "baseline.json"
        assert (
            _main(
                ["--baseline", str(path), "--update-baseline"],
                measure=_fake_measure(1.0, 1.6, 0.5),
                count_ops=_fake_count(1000),
            )
            == 0
        )
        written = json.loads(path.read_text())
        assert written["op_counts"]["bounds"] == {"r2dreamer": 1000}
        entry = written["machines"][FAKE_KEY]
        assert entry["ratios"] == pytest.approx(
            {"dreamer/r2dreamer": 1.6, "r2dreamer/matmul": 2.0, check_regression.DEMO_RATIO: 2.0}
        )
        assert written["tolerance"] == 0.25 and entry["measured_on"]["cpu_model"] == "fake"
        assert entry["measured_on"]["cpu_capability"] == "AVX2" and entry["measured_on"]["native_bf16"] is False
        assert len(entry["measured_on"]["runs"]) == 3
        assert _main(["--baseline", str(path)], measure=_fake_measure(1.0, 1.6, 0.5), count_ops=_fake_count(1000)) == 0
        # One kernel more than the committed count is a regression: the bound is exact.
        assert _main(["--baseline", str(path)], measure=_fake_measure(1.0, 1.6, 0.5), count_ops=_fake_count(1001)) == 1

    def test_the_loop_overhead_bound(self, tmp_path, capsys):
        path = _write_baseline(tmp_path / "baseline.json", {"dreamer/r2dreamer": 1.4})
        baseline = json.loads(path.read_text())
        baseline["loop"] = {"max_overhead": 0.3}
        path.write_text(json.dumps(baseline))

        def loop(overhead):
            return lambda: {"case": "sync:serial:1", "overhead": overhead, "efficiency": 1 - overhead}

        run = partial(_main, ["--baseline", str(path)], measure=_fake_measure(1.0, 1.5, 0.5))
        assert run(loop=loop(0.1)) == 0
        assert run(loop=loop(0.45)) == 1
        assert "training-loop overhead (sync:serial:1): 45.0% of wall time, above the bound 30.0%" in (
            capsys.readouterr().err
        )

    def test_bench_train_cases_and_expected_time(self):
        assert bench_train.parse_cases("sync:serial:1,async:parallel:4")[1] == bench_train.Case("async", "parallel", 4)
        with pytest.raises(ValueError, match="case 'sync:threads:1' must read collection:backend:num_envs"):
            bench_train.parse_cases("sync:threads:1")
        # Sync collection and updates take turns; async ones overlap.
        assert bench_train.expected_seconds("sync", 2.0, 3.0, 0.5) == 5.5
        assert bench_train.expected_seconds("async", 2.0, 3.0, 0.5) == 3.5

    def test_update_baseline_keeps_the_other_machines(self, tmp_path):
        path = _write_baseline(tmp_path / "baseline.json", {"dreamer/r2dreamer": 1.4}, key="other")
        _main(
            ["--baseline", str(path), "--update-baseline"],
            measure=_fake_measure(1.0, 1.6, 0.5),
            count_ops=_fake_count(1000),
        )
        assert set(json.loads(path.read_text())["machines"]) == {"other", FAKE_KEY}

    @staticmethod
    def _machines(path: Path, **entries) -> Path:
        machines = {
            f"{name} | {isa} | native bf16 {'yes' if bf16 else 'no'}": {
                "ratios": ratios,
                "measured_on": {"cpu_model": name, "cpu_capability": isa, "native_bf16": bf16},
            }
            for name, (isa, bf16, ratios) in entries.items()
        }
        path.write_text(json.dumps({"tolerance": 0.25, "machines": machines}))
        return path

    def test_another_cpu_of_a_known_class_is_checked_loosely(self, tmp_path, capsys):
        # "fake" (AVX2, no native bf16) has no entry: the unit ratios are checked against the highest of its
        # class (A) times 1.5, dreamer/r2dreamer against the lowest known machine's.
        path = self._machines(
            tmp_path / "baseline.json",
            A=("AVX2", False, {"dreamer/r2dreamer": 1.5, "r2dreamer/matmul": 2.0}),
            B=("AVX512", True, {"dreamer/r2dreamer": 1.4, "r2dreamer/matmul": 3.0}),
        )
        # 2.8 < 2.0 * 1.5: another CPU of the class may read higher
        assert _main(["--baseline", str(path)], measure=_fake_measure(0.7, 0.77, 0.25)) == 0
        assert (
            "no baseline for 'fake | AVX2 | native bf16 no': unit ratios checked against the highest of "
            "class 'AVX2, native bf16 no' x 1.5" in capsys.readouterr().out
        )
        # a uniform 2x slowdown (2.0 -> 4.0) is caught even here
        assert _main(["--baseline", str(path)], measure=_fake_measure(1.0, 1.1, 0.25)) == 1
        assert "REGRESSION r2dreamer/matmul: measured 4.000, baseline 2.000, above the allowed 3.000" in (
            capsys.readouterr().err
        )
        # 1.0 < 1.4 * 0.75: a regression on any machine
        assert _main(["--baseline", str(path)], measure=_fake_measure(0.5, 0.5, 0.25)) == 1
        assert "REGRESSION dreamer/r2dreamer: measured 1.000, baseline 1.400" in capsys.readouterr().err

    def test_one_model_name_of_two_classes_is_two_machines(self, tmp_path):
        # "AMD EPYC" names AVX2-only and AVX-512 CPUs: the key holds the class, so neither borrows the other's entry.
        path = self._machines(tmp_path / "baseline.json", fake=("AVX512", True, {"r2dreamer/matmul": 4.0}))
        checked, note = check_regression.baseline_for(json.loads(path.read_text()), FAKE_MACHINE)
        assert note is not None and checked["ratios"]["r2dreamer/matmul"] == 4.0  # only as its ISA's nearest
        assert "class 'any'" in note

    def test_two_cores_behind_one_model_name_are_two_machines(self):
        # A VM's "AMD EPYC" is a Zen 1 or a Zen 3: the x86 family and model keep their entries apart.
        zen1 = {
            "cpu_model": "AMD EPYC",
            "cpu_family_model": "family 23 model 1",
            "cpu_capability": "AVX2",
            "native_bf16": False,
        }
        zen3 = {**zen1, "cpu_family_model": "family 25 model 1"}
        baseline = {
            "tolerance": 0.25,
            "machines": {check_regression.machine_key(zen1): {"ratios": {"cpu_demo/matmul": 4.3}, "measured_on": zen1}},
        }
        own, note = check_regression.baseline_for(baseline, zen1)
        assert note is None and own["ratios"] == {"cpu_demo/matmul": 4.3}
        checked, note = check_regression.baseline_for(baseline, zen3)
        assert note.startswith("no baseline for 'AMD EPYC (family 25 model 1) | AVX2 | native bf16 no'")
        assert checked["tolerances"]["cpu_demo/matmul"] == check_regression.UNKNOWN_MACHINE_FACTOR - 1
        # an entry measured before families were recorded serves every family of its name and class
        legacy = {**zen1, "cpu_family_model": None}
        baseline["machines"] = {
            check_regression.machine_key(legacy): {"ratios": {"cpu_demo/matmul": 5.0}, "measured_on": legacy}
        }
        assert check_regression.baseline_for(baseline, zen3) == (
            {"ratios": {"cpu_demo/matmul": 5.0}, "tolerance": 0.25},
            None,
        )

    def test_machine_info_names_the_x86_family(self):
        family = bench_update.machine_info(torch.device("cpu"))["cpu_family_model"]
        if platform.machine() in ("x86_64", "AMD64") and Path("/proc/cpuinfo").exists():
            assert re.fullmatch(r"family \d+ model \d+", family)
        else:
            assert family is None

    def test_the_committed_baseline_has_both_cpu_classes(self):
        committed = json.loads((Path(check_regression.__file__).parent / "baseline.json").read_text())
        classes = {
            (e["measured_on"]["cpu_capability"], e["measured_on"]["native_bf16"])
            for e in committed["machines"].values()
        }
        assert ("AVX2", False) in classes and ("AVX512", True) in classes
        for key, entry in committed["machines"].items():
            assert key == check_regression.machine_key(entry["measured_on"])
            assert set(entry["ratios"]) <= set(check_regression.REGRESSES_WHEN)
            assert set(check_regression.MACHINE_INDEPENDENT) <= set(entry["ratios"])
        avx2 = [e for e in committed["machines"].values() if e["measured_on"]["cpu_capability"] == "AVX2"]
        assert all(set(e["ratios"]) == set(check_regression.REGRESSES_WHEN) for e in avx2)
        assert committed["op_counts"]["settings"]["methods"] == list(check_regression.COUNT_SETTINGS["methods"])
        assert set(committed["op_counts"]["bounds"]) == set(check_regression.COUNT_SETTINGS["methods"])

    def test_unknown_baseline_ratio_raises(self):
        with pytest.raises(ValueError, match="baseline ratio 'planet/r2dreamer' is unknown"):
            check_regression.find_regressions({}, {"ratios": {"planet/r2dreamer": 1.0}, "tolerance": 0.25})


class TestCountOps:
    def test_phases_add_up_and_the_count_repeats(self):
        settings = dict(size="tiny", batch=2, length=4, horizon=3)
        first = bench_update.count_ops(("r2dreamer", "dreamer"), **settings)
        again = bench_update.count_ops(("r2dreamer", "dreamer"), **settings)
        json.dumps(first)
        for method, entry in first["methods"].items():
            assert entry["total"] == sum(entry["phases"].values()) == again["methods"][method]["total"]
            phases = entry["phases"]
            # every phase of an update launches kernels
            assert all(phases[p] > 0 for p in op_count.PHASES), phases
        # the decoder's forward and backward are extra work
        assert first["methods"]["dreamer"]["total"] > first["methods"]["r2dreamer"]["total"]

    def test_one_more_op_in_a_phase_is_counted_there(self):
        from torch import nn

        class Double(nn.Module):
            def forward(self, x):
                return x * 2

        class Loss(nn.Module):
            def __init__(self, extra: int):
                super().__init__()
                self.model_loss, self.actor_loss, self.value_loss = Double(), Double(), Double()
                self.extra = extra

            def update(self):
                x = self.model_loss(torch.ones(3))
                for _ in range(self.extra):
                    x = self.model_loss(x)
                return x.view(3, 1).sum()

        loss0, loss1 = Loss(0), Loss(1)
        c0, c1 = op_count.count_update_ops(loss0.update, loss0), op_count.count_update_ops(loss1.update, loss1)
        # a kernel per model_loss call (the doubling), none for the view
        assert c0["phases"]["world_model"] == 1 and c1["phases"]["world_model"] == 2
        assert c1["total"] == c0["total"] + 1
        assert "aten::view" not in c0["top_ops"]
