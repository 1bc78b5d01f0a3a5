from __future__ import annotations

import json
import logging
import os
import shutil

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before dm_control)

pytest.importorskip("dm_control")

from run_configs import train_config  # noqa: E402
from torchrl_r2 import R2DreamerConfig  # noqa: E402
from torchrl_r2.training import RunConfig, RunEnvSettings, Trainer, TrainSettings  # noqa: E402
from torchrl_r2.training.frames import learner_batch  # noqa: E402
from torchrl_r2.training.replay import sample_rows, stored_rows, write_back  # noqa: E402
from torchrl_r2.training.run_config import configs_from_dict  # noqa: E402


def _configs(run_dir, **train):
    model = R2DreamerConfig(size="tiny", imagination_horizon=3, warmup_updates=0, lr=1e-3)
    fields = dict(
        task="cartpole_balance",
        image_size=32,
        time_limit=60,  # 30 agent steps per episode: episodes end during the run
        frames=280,  # 70 agent steps per env: the run stops inside each env's third episode
        num_envs=2,
        steps_per_collect=10,
        batch_size=2,
        batch_length=8,
        train_ratio=8,
        replay_capacity=1000,
        eval_every=200,
        eval_episodes=1,
        final_episodes=2,
        video_every=1,
        log_every=100,
        checkpoint_every=200,
        run_dir=str(run_dir),
        threads=1,
        progress=False,
    )
    fields.update(train)
    return model, train_config(**fields)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("run")
    trainer = Trainer(*_configs(run_dir))
    summary = trainer.run()
    trainer.saved_parameters = [p.detach().clone() for p in trainer.agent.nets.parameters()]
    return run_dir, trainer, summary


class TestTrainer:
    def test_run_directory(self, finished_run):
        run_dir, trainer, summary = finished_run
        assert summary["frames"] >= 280 and summary["updates"] > 0 and summary["episodes"] >= 4
        for name in ("config.json", "eval.jsonl", "curve.png", "summary.json"):
            assert (run_dir / name).is_file(), name
        assert list((run_dir / "videos").glob("*.gif"))
        assert (run_dir / "checkpoints" / "latest").is_file()
        scalars = run_dir / "logs" / "scalars"
        logged = {p.relative_to(scalars).as_posix() for p in scalars.rglob("*.csv")}
        assert {"eval/return.csv", "fps.csv", "train/loss_model_barlow.csv", "train/episode_return.csv"} <= logged
        evals = [json.loads(line) for line in (run_dir / "eval.jsonl").read_text().splitlines()]
        assert evals[0]["frames"] == 0 and evals[-1]["frames"] == summary["frames"]
        # The training episodes' returns (curve.png draws them too), one line each, in frame order.
        episodes = [json.loads(line) for line in (run_dir / "train_episodes.jsonl").read_text().splitlines()]
        assert len(episodes) == summary["episodes"] == len(trainer.evaluator.train_episodes)
        assert [e["frames"] for e in episodes] == sorted(e["frames"] for e in episodes)

    def test_the_precision_that_ran_and_why_is_recorded(self, finished_run):
        run_dir, trainer, summary = finished_run
        expected = trainer.precision.as_dict()
        assert trainer.config.train.mixed_precision == "auto" and expected["setting"] == "auto"
        assert expected["dtype"] == ("bfloat16" if expected["native_bf16"] else "float32")
        assert json.loads((run_dir / "config.json").read_text())["resolved"]["mixed_precision"] == expected
        assert json.loads((run_dir / "summary.json").read_text())["resolved"]["mixed_precision"] == expected
        assert summary["resolved"]["mixed_precision"] == expected
        assert trainer.agent.stepper.mixed_precision == expected["mixed_precision"]

    def test_replay_slices_follow_one_env_stream_across_episodes(self, finished_run):
        _, trainer, _ = finished_run
        torch.manual_seed(0)
        rows, _ = sample_rows(trainer.buffer, 64, 9)
        stream, step, episode = rows["stream"], rows["step"], rows["episode"]
        assert (stream == stream[:, :1]).all() and (step[:, 1:] - step[:, :-1] == 1).all()
        # 30-step episodes: some slices run into the next episode, always from a last frame to a first.
        change = episode[:, 1:] != episode[:, :-1]
        assert change.any()
        assert rows["is_first"][:, 1:][change].all() and rows["done"][:, :-1][change].all()
        # The learner restarts the RSSM exactly on the steps into a first frame.
        batch = learner_batch(rows, "pixels")
        assert torch.equal(batch["is_init"].squeeze(-1), rows["is_first"][:, 1:].squeeze(-1))

    def test_write_back_sets_the_rows_of_the_encoded_frames(self, finished_run):
        _, trainer, _ = finished_run
        rows, index = sample_rows(trainer.buffer, 2, 9)
        batch = learner_batch(rows, "pixels")
        trainer.agent.update(batch)
        before = stored_rows(trainer.buffer).get("belief")[index[:, 0]].clone()
        write_back(trainer.buffer, batch, index)
        stored = stored_rows(trainer.buffer).get("belief")
        torch.testing.assert_close(stored[index[:, 1:]], batch["replay_context", "belief"])
        if not (index[:, :1] == index[:, 1:].reshape(1, -1)).any():  # context rows no other slice wrote
            torch.testing.assert_close(stored[index[:, 0]], before)

    def test_resume_restores_counters_and_replay(self, finished_run, tmp_path):
        run_dir, trainer, summary = finished_run
        # A copy: the module's other tests read the finished run as it was, in any order.
        run_dir = shutil.copytree(run_dir, tmp_path / "resumed")
        model, train = _configs(run_dir, frames=360, resume=str(run_dir))
        resumed = Trainer(model, train)
        assert (resumed.frames, resumed.updates, resumed.counters.episodes) == (
            trainer.frames,
            trainer.updates,
            trainer.counters.episodes,
        )
        assert len(resumed.buffer) == len(trainer.buffer)
        rows = len(trainer.buffer)
        for key in ["reward", "episode", "action", "stream", "step"]:
            torch.testing.assert_close(stored_rows(resumed.buffer).get(key), stored_rows(trainer.buffer).get(key))
        assert resumed.history == trainer.history
        assert resumed.evaluator.train_episodes == trainer.evaluator.train_episodes
        for a, b in zip(resumed.agent.nets.parameters(), trainer.saved_parameters):
            torch.testing.assert_close(a.detach(), b)
        result = resumed.run()
        assert result["frames"] >= 360 and result["updates"] > summary["updates"]
        stored = stored_rows(resumed.buffer)
        old, new = stored[:rows], stored[rows:]
        assert trainer.counters.stream.pending["open"].all()  # both envs stopped inside an episode
        for env in range(trainer.config.env.num_envs):
            mine = new[new["stream"] == env]
            # The interrupted episode is closed by its newest frame, truncated; a new episode follows.
            closed, first = mine[0], mine[1]
            assert closed["done"] and closed["truncated"] and not closed["terminated"]
            assert closed["episode"] == old["episode"][old["stream"] == env][-1]
            assert torch.equal(closed["pixels"], trainer.counters.stream.pending["pixels"][env])
            assert first["is_first"] and first["episode"] > old["episode"].max()
            steps = stored["step"][stored["stream"] == env]
            assert torch.equal(steps, torch.arange(len(steps)))  # one unbroken stream per env

    def test_random_shift_augments_replay_batches(self, finished_run, tmp_path, monkeypatch):
        _, finished, _ = finished_run
        trainer = Trainer(*_configs(tmp_path / "da", random_shift=2, latent_write_back=False))
        assert (trainer.augment.pad, trainer.augment.same_across_time) == (2, True)
        torch.manual_seed(0)
        rows, index = sample_rows(finished.buffer, 2, 9)
        original = rows["pixels"][:, 1:].clone()
        seen = []
        monkeypatch.setattr("torchrl_r2.training.trainer.sample_rows", lambda *args: (rows.clone(), index))
        monkeypatch.setattr(trainer.agent, "update", lambda sample: seen.append(sample["next", "pixels"]))
        trainer.counters.learning, trainer.counters.agent_steps = True, 4
        trainer._train()
        assert seen and not torch.equal(seen[0], original)
        padded = torch.nn.functional.pad(original.flatten(0, 1).float(), (2,) * 4, mode="replicate")
        padded = padded.unflatten(0, original.shape[:2])
        for b in range(original.shape[0]):
            # One offset reproduces every frame of the sequence.
            crops = [padded[b, ..., dy : dy + 32, dx : dx + 32] for dy in range(5) for dx in range(5)]
            assert any(torch.equal(crop.to(torch.uint8), seen[0][b]) for crop in crops)

    def test_random_shift_needs_pixels(self, tmp_path):
        with pytest.raises(ValueError, match="random_shift=3"):
            RunConfig(env=RunEnvSettings(from_pixels=False), train=TrainSettings(random_shift=3))

    def test_random_shift_is_refused_with_dreamerpro(self, tmp_path):
        model, train = _configs(tmp_path, random_shift=3)
        model = R2DreamerConfig(size="tiny", method="dreamerpro")
        with pytest.raises(
            ValueError,
            match=r"random_shift=3 with model.method='dreamerpro': DreamerPro already augments its own inputs",
        ):
            Trainer(model, train)

    def test_one_checkpoint_per_frame_count_and_compile_warms_up_once(self, tmp_path, monkeypatch):
        from torchrl_r2.stepper import R2DreamerStepper

        warmups = []

        def fake_warmup(stepper, sample):  # compiling on CPU takes minutes: record and run eagerly
            warmups.append(sample.batch_size)
            stepper._train_step, stepper._ready = stepper._forward_backward, True

        monkeypatch.setattr(R2DreamerStepper, "warmup", fake_warmup)
        # The periodic checkpoint at 80 frames already holds the evaluation at 80: the end of
        # the run must not write the same state again (which would prune the previous one).
        trainer = Trainer(
            *_configs(
                tmp_path, frames=80, checkpoint_every=40, eval_every=40, compile=True, keep_checkpoints=2, video_every=0
            )
        )
        summary = trainer.run()
        assert summary["updates"] > 0 and warmups == [torch.Size([2, 8])]
        names = sorted(p.name for p in (tmp_path / "checkpoints").glob("step_*"))
        assert names == ["step_0000000040", "step_0000000080"]

    @pytest.mark.filterwarnings("ignore:The .grad attribute of a Tensor that is not a leaf:UserWarning")
    def test_regional_compile_compiles_the_cells_without_a_warm_up(self, tmp_path, monkeypatch):
        import torchrl_r2.agent as agent_module
        from torchrl_r2.cells import get_cell
        from torchrl_r2.regional_compile import find_cells
        from torchrl_r2.stepper import R2DreamerStepper

        def no_warmup(stepper, sample):
            raise AssertionError("train.compile=regional compiles its cells lazily, without stepper.warmup")

        compiled, real = [], agent_module.compile_cells

        def cheap(module, **options):  # Inductor takes minutes on this CPU; Dynamo's capture is what is wired
            compiled.append(module)
            return real(module, backend="aot_eager", **options)

        monkeypatch.setattr(R2DreamerStepper, "warmup", no_warmup)
        monkeypatch.setattr(agent_module, "compile_cells", cheap)
        trainer = Trainer(
            *_configs(tmp_path, frames=40, checkpoint_every=40, eval_every=40, compile="regional", video_every=0)
        )
        assert trainer.config.train.compile == "regional"
        summary = trainer.run()
        rollout, actor_loss = find_cells(trainer.agent.loss_module)
        assert summary["updates"] > 0 and compiled == [trainer.agent.loss_module]
        assert get_cell(rollout, "posterior_step") and get_cell(actor_loss, "imagine_step")

    def test_one_log_line_says_which_precision_runs_and_why(self, tmp_path, caplog, monkeypatch):
        import torchrl_r2.precision as precision

        monkeypatch.setattr(precision, "native_bf16", lambda device: (False, "CPU AVX2, stubbed"))
        with caplog.at_level(logging.INFO, logger="torchrl_r2.training.trainer"):
            trainer = Trainer(*_configs(tmp_path))
        lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("precision:")]
        assert lines == ["precision: float32 (auto: no native bf16 (CPU AVX2, stubbed), so float32)"]
        assert not trainer.agent.stepper.mixed_precision

    def test_bad_resume_path(self, tmp_path):
        with pytest.raises(FileNotFoundError, match="no checkpoint there"):
            Trainer(*_configs(tmp_path / "new", resume=str(tmp_path / "missing")))


class TestConfigs:
    def test_hydra_groups(self):
        model, train = configs_from_dict(
            {
                "env": {"task": "reacher_easy", "num_envs": 2},
                "model": {"size": "tiny", "method": {"name": "dreamer"}},
                "train": {"steps": 5000, "batch_size": 4},
                "eval": {"every": 1000, "episodes": 2, "final_episodes": 4, "random_baseline": True},
                "logger": {"backend": "none"},
                "checkpoint": {"every": 2000, "keep": 1},
                "seed": 3,
            },
            run_dir="/tmp/x",
        )
        assert (model.method.name, train.env.task, train.train.steps, train.eval.every) == (
            "dreamer",
            "reacher_easy",
            5000,
            1000,
        )
        assert (train.logger.backend, train.checkpoint.keep, train.seed, train.run_dir) == ("none", 1, 3, "/tmp/x")
        assert (train.eval.final_episodes, train.eval.random_baseline) == (4, True)

    def test_final_evaluation_defaults(self):
        _, train = configs_from_dict({})
        assert (train.eval.final_episodes, train.eval.random_baseline) == (10, False)

    @pytest.mark.parametrize(
        ("cfg", "error", "message"),
        [
            ({"eval": {"often": 1}}, TypeError, "eval.often"),
            ({"oops": 1}, TypeError, "oops"),
            ({"train": {"batch_length": 1}}, ValueError, "^train.batch_length must be >= 2"),
            ({"logger": {"backend": "mlflow"}}, ValueError, "^logger.backend='mlflow'"),
            (
                {"model": {"method": {"name": "r2dreamer", "lambda_barlow": -1.0}}},
                ValueError,
                "BarlowTwinsSettings.lambda_barlow",
            ),
            ({"model": {"barlow_twins": {"lambda_barlow": -1.0}}}, TypeError, "barlow_twins"),
            ({"eval": {"final_episodes": 0}}, ValueError, "^eval.final_episodes must be >= 1, got 0"),
            ({"eval": {"final_episodes": 2.5}}, TypeError, "^eval.final_episodes must be an int"),
            ({"eval": {"random_baseline": "yes"}}, TypeError, "^eval.random_baseline must be a bool"),
        ],
    )
    def test_invalid(self, cfg, error, message):
        with pytest.raises(error, match=message):
            configs_from_dict(cfg)
