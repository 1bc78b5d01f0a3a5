"""Both analysis commands end to end on run directories that a short Trainer run wrote."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from functools import partial

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before dm_control)

pytest.importorskip("dm_control")

from matplotlib.image import imread  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402
from torchrl.envs.utils import ExplorationType, set_exploration_type  # noqa: E402

from torchrl_r2 import R2DreamerConfig  # noqa: E402
from torchrl_r2.analysis import export, figures, load_policy, make_policy_env, saliency  # noqa: E402
from torchrl_r2.analysis.runs import configs_from_saved, load_agent, read_eval_history  # noqa: E402
from torchrl_r2.settings import BarlowTwinsSettings, DreamerProSettings  # noqa: E402
from torchrl_r2.training import (  # noqa: E402
    CheckpointSettings,
    EvalSettings,
    LoggerSettings,
    RunConfig,
    RunEnvSettings,
    Trainer,
    TrainSettings,
)
from torchrl_r2.training.checkpoint import resolve_checkpoint  # noqa: E402
from torchrl_r2.training.safe_load import ArtefactError  # noqa: E402


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("runs") / "reacher_easy_seed3"
    train = RunConfig(
        env=RunEnvSettings(task="reacher_easy", image_size=32, time_limit=20, num_envs=1),
        train=TrainSettings(
            steps=40, steps_per_collect=10, batch_size=2, batch_length=4, train_ratio=8, replay_capacity=100
        ),
        eval=EvalSettings(every=20, episodes=1, video_every=0),
        logger=LoggerSettings(log_every=40, backend="none"),
        checkpoint=CheckpointSettings(every=40),
        threads=1,
        progress=False,
        seed=3,
        run_dir=str(run_dir),
    )
    trainer = Trainer(R2DreamerConfig(size="tiny", imagination_horizon=2, warmup_updates=0), train)
    trainer.run()
    return run_dir, trainer


def test_load_agent_restores_the_trained_networks(finished_run):
    run, trainer = finished_run
    assert trainer.updates > 0
    agent, model, train = load_agent(run)
    assert (model.size, train.env.task, train.seed) == ("tiny", "reacher_easy", 3)
    assert (model.optimizer, model.straight_through) == ("laprop", "gumbel")  # as saved
    assert type(agent.optimizer) is type(trainer.agent.optimizer)
    for loaded, trained in zip(agent.nets.parameters(), trainer.agent.nets.parameters()):
        torch.testing.assert_close(loaded, trained.detach())


def test_load_agent_reads_a_checkpoint_saved_with_flat_method_settings(finished_run, tmp_path):
    # Checkpoints written before the methods' settings were nested hold, e.g., "lambda_barlow"
    # and "dreamer_pro_shift" at the top of the model config.
    run, trainer = finished_run
    checkpoint = tmp_path / "step_old"
    shutil.copytree(next((run / "checkpoints").glob("step_*")), checkpoint)
    saved = torch.load(checkpoint / "state.pt", weights_only=True)
    model = saved["state"]["config"]["model"]
    barlow, weights = model.pop("method"), model.pop("loss_weights")
    model.pop("method_modules")
    model.update(
        rep_loss=barlow.pop("name"),
        lambda_barlow=barlow["lambda_barlow"],
        redundancy_weight=barlow["redundancy_weight"],
        barlow_eps=barlow["eps"],
        lambda_infonce=1.0,
        lambda_reconstruction=1.0,
        dreamer_pro_shift=3,
        prototype_temperature=0.1,
        num_prototypes=2500,
        lambda_reward=weights["loss_model_reward"],
        lambda_continue=weights["loss_model_continue"],
        lambda_dynamic=weights["loss_model_dynamic"],
        lambda_representation=weights["loss_model_representation"],
        replay_value_weight=weights["loss_replay_value"],
    )
    torch.save(saved, checkpoint / "state.pt")
    agent, loaded, _ = load_agent(checkpoint)
    assert loaded == trainer.model_config
    for restored, trained in zip(agent.nets.parameters(), trainer.agent.nets.parameters()):
        torch.testing.assert_close(restored, trained.detach())


def test_saliency_command(finished_run, tmp_path):
    run, _ = finished_run
    checkpoint = next((run / "checkpoints").glob("step_*"))
    out = tmp_path / "saliency.png"
    # The same weights through a checkpoint directory and through the run directory.
    maps = saliency.main([str(checkpoint), str(run), "--seeds", "0", "3", "--out", str(out), "--scale", "2"])
    assert sorted(maps) == sorted((str(path), seed) for path in (checkpoint, run) for seed in (0, 3))
    for seed in (0, 3):
        torch.testing.assert_close(maps[(str(checkpoint), seed)], maps[(str(run), seed)])
    assert not torch.equal(maps[(str(run), 0)], maps[(str(run), 3)])  # two env seeds, two first frames
    for grid in maps.values():
        # 32x32 frame, stride 5: a 7x7 grid of finite, non-negative, not all zero scores
        assert grid.shape == (7, 7) and torch.isfinite(grid).all() and (grid >= 0).all() and grid.max() > 0
    image = imread(out)
    assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 400


def test_figures_command(finished_run, tmp_path):
    run, _ = finished_run
    summary = figures.main([str(run.parent), "--out", str(tmp_path), "--points", "3", "--reps", "200"])
    aggregate = summary["aggregate"]["r2dreamer"]
    assert aggregate["tasks"] == ["reacher_easy"] and aggregate["mean"]["seeds"] == [3]
    assert aggregate["mean"]["frames"] == [0.0, 20.0, 40.0]
    # One task and one seed: the aggregate is the run's own eval return, with zero spread.
    returns = [entry["return_mean"] for entry in read_eval_history(run)]
    assert aggregate["mean"]["mean"] == pytest.approx(returns) and aggregate["median"]["std"] == [0.0] * 3
    assert (tmp_path / "tasks.png").is_file() and (tmp_path / "aggregate.png").is_file()
    # The finished run is scored: its final return, normalised by DMC's 1000.
    final = json.loads((run / "summary.json").read_text())["final_eval_return"]
    (row,) = summary["scores"]
    assert (row["task"], row["seeds"], row["mean"]) == ("reacher_easy", [3], pytest.approx(final))
    assert summary["aggregates"]["dmc"]["estimates"]["r2dreamer"]["iqm"]["value"] == pytest.approx(final / 1000)


def test_evaluate_command_reevaluates_the_checkpoint(finished_run, tmp_path):
    from torchrl_r2.analysis import evaluate

    run, _ = finished_run
    out = tmp_path / "eval.json"
    result = evaluate.main([str(run), "--episodes", "2", "--seed", "7", "--out", str(out)])
    assert result["policy"] == "checkpoint" and result["task"] == "reacher_easy"
    assert result["episodes"] == 2 and len(result["returns"]) == 2
    assert result["frames"] == 40
    # reacher_easy pays at most 1 per frame over a 20-frame episode.
    assert all(0.0 <= value <= 20.0 for value in result["returns"])
    assert json.loads(out.read_text())["returns"] == result["returns"]
    # Same seeds, same mode actions: the same returns.
    again = evaluate.evaluate_run(run, episodes=2, seed=7)
    assert again["returns"] == result["returns"]


def test_evaluate_random_copies_the_run_settings_and_is_seeded(finished_run):
    from torchrl_r2.analysis import evaluate

    run, _ = finished_run
    first = evaluate.main(["--random", str(run), "--episodes", "3", "--seed", "5"])
    assert first["policy"] == "random" and first["task"] == "reacher_easy" and first["episodes"] == 3
    assert first["return_std"] == pytest.approx(torch.tensor(first["returns"], dtype=torch.float64).std().item())
    assert first["return_stderr"] == pytest.approx(first["return_std"] / 3**0.5)
    second = evaluate.evaluate_random("reacher_easy", episodes=3, seed=5, action_repeat=2, time_limit=20)
    assert second["returns"] == first["returns"]


def test_evaluate_command_needs_a_run_or_a_task():
    from torchrl_r2.analysis import evaluate

    with pytest.raises(SystemExit):
        evaluate.main([])
    with pytest.raises(ValueError, match="episodes=0"):
        evaluate.evaluate_random("reacher_easy", episodes=0)


def test_configs_saved_before_the_maths_options_keep_torchrl_maths():
    old = {"model": {"size": "tiny", "unimix": 0.01}, "train": {"task": "reacher_easy"}}
    model, _ = configs_from_saved(old)
    assert (model.straight_through, model.kl_unimix, model.discount_first_step, model.optimizer) == (
        "probs",
        0.01,
        False,
        "torchrl",
    )
    new = {
        "model": {
            "size": "tiny",
            "optimizer": "laprop",
            "straight_through": "gumbel",
            "kl_unimix": 0.0,
            "discount_first_step": True,
        },
        "train": {},
    }
    assert configs_from_saved(new)[0] == R2DreamerConfig(size="tiny")


def test_configs_saved_with_flat_method_settings_map_onto_the_method():
    flat = {
        "size": "tiny",
        "rep_loss": "dreamerpro",
        "lambda_barlow": 0.1,
        "redundancy_weight": 1e-3,
        "barlow_eps": 1e-6,
        "lambda_reconstruction": 2.0,
        "lambda_infonce": 0.5,
        "lambda_swav": 0.9,
        "lambda_temporal": 0.8,
        "lambda_norm": 0.7,
        "num_prototypes": 64,
        "prototype_dim": 8,
        "prototype_temperature": 0.2,
        "sinkhorn_eps": 0.1,
        "sinkhorn_iterations": 4,
        "freeze_prototypes_updates": 5,
        "target_encoder_tau": 0.1,
        "dreamer_pro_shift": 2,
        "prototype_warm_up": 0,
        "optimizer": "laprop",
        "straight_through": "gumbel",
        "kl_unimix": 0.0,
        "discount_first_step": True,
    }
    model, _ = configs_from_saved({"model": flat, "train": {}})
    assert model.method == DreamerProSettings(
        lambda_swav=0.9,
        lambda_temporal=0.8,
        lambda_norm=0.7,
        num_prototypes=64,
        prototype_dim=8,
        temperature=0.2,
        sinkhorn_eps=0.1,
        sinkhorn_iterations=4,
        freeze_prototypes_updates=5,
        target_encoder_tau=0.1,
        shift=2,
        warm_up=0,
    )
    barlow, _ = configs_from_saved({"model": {**flat, "rep_loss": "r2dreamer"}, "train": {}})
    assert barlow.method == BarlowTwinsSettings(lambda_barlow=0.1, redundancy_weight=1e-3, eps=1e-6)
    # A config saved in today's layout (Trainer's config.json, via asdict) comes back as it was.
    assert configs_from_saved({"model": dataclasses.asdict(model), "train": {}})[0] == model


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            "shape",
            r"'loss_module\.model_loss\.world_model\.module\.0\.module\.layers\.0\.weight' is float32 \(1, 2\); "
            r"the model expects float32 \(.*\)",
        ),
        (
            "dtype",
            r"'loss_module\.model_loss\.world_model\.module\.0\.module\.layers\.0\.weight' is float64 .*; "
            r"the model expects float32",
        ),
    ],
)
def test_load_agent_names_a_tensor_that_does_not_fit_the_model(finished_run, tmp_path, change, message):
    run, _ = finished_run
    checkpoint = tmp_path / "step_changed"
    shutil.copytree(next((run / "checkpoints").glob("step_*")), checkpoint)
    saved = torch.load(checkpoint / "state.pt", weights_only=True)
    weights = saved["state"]["agent"]["loss_module"]
    name = next(iter(weights))
    weights[name] = torch.zeros(1, 2) if change == "shape" else weights[name].double()
    torch.save(saved, checkpoint / "state.pt")
    with pytest.raises(ArtefactError, match=r"state\.pt: " + message):
        load_agent(checkpoint)


def test_load_agent_refuses_a_checkpoint_that_would_run_code(finished_run, tmp_path):
    run, _ = finished_run
    checkpoint, marker = tmp_path / "step_hostile", tmp_path / "marker"
    shutil.copytree(next((run / "checkpoints").glob("step_*")), checkpoint)
    saved = torch.load(checkpoint / "state.pt", weights_only=True)
    saved["state"]["history"] = _Hostile(marker)
    torch.save(saved, checkpoint / "state.pt")
    with pytest.raises(ArtefactError, match=r"refused: loading it would call posix\.system"):
        load_agent(checkpoint)
    assert not marker.exists()


class _Hostile:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.fixture(scope="module")
def policy_file(finished_run, tmp_path_factory):
    """The finished run exported once (a module-level fixture: pytest 9 deprecates class-scoped
    fixtures defined as instance methods, and our warnings-as-errors turn that into a setup error)."""
    run, _ = finished_run
    return export.main([str(run), "--out", str(tmp_path_factory.mktemp("export") / "policy.pt")])


class TestPolicyFile:
    def test_it_holds_the_acting_networks_and_config_as_plain_data(self, policy_file, finished_run):
        run, trainer = finished_run
        content = torch.load(policy_file, weights_only=True)  # no code can run, no allowlist needed
        assert (content["kind"], content["format"], sorted(content["weights"])) == (
            "torchrl_r2.policy",
            1,
            ["actor", "encoder", "posterior", "prior"],
        )
        assert content["config"]["env"]["task"] == "reacher_easy" and content["frames"] == trainer.frames
        checkpoint = sum(p.stat().st_size for p in resolve_checkpoint(run).rglob("*") if p.is_file())
        assert policy_file.stat().st_size < checkpoint / 2  # no replay, critic, heads or optimiser state

    @pytest.mark.parametrize("exploration", [ExplorationType.RANDOM, ExplorationType.DETERMINISTIC])
    def test_its_first_action_on_a_reset_is_the_training_agents(self, policy_file, finished_run, exploration):
        _, trainer = finished_run
        policy = load_policy(policy_file)
        env = make_policy_env(policy_file, seed=5)
        try:
            reset = env.reset()
        finally:
            env.close()
        actions = []
        for acting in (trainer.agent.policy, policy):
            torch.manual_seed(11)  # the same noise: the posterior's and the actor's samples
            with set_exploration_type(exploration), torch.no_grad():
                actions.append(acting(reset.clone())["action"])
        assert actions[0].shape == (2,)
        torch.testing.assert_close(actions[1], actions[0], rtol=0, atol=0)

    def test_a_users_collector_runs_it(self, policy_file):
        collector = Collector(
            partial(make_policy_env, policy_file), load_policy(policy_file), frames_per_batch=6, total_frames=6
        )
        try:
            (batch,) = list(collector)
        finally:
            collector.shutdown()
        assert batch["action"].shape == (6, 2) and batch["next", "pixels"].dtype == torch.uint8

    def test_a_hostile_or_foreign_file_is_refused(self, policy_file, tmp_path):
        marker = tmp_path / "marker"
        hostile = tmp_path / "hostile.pt"
        content = torch.load(policy_file, weights_only=True)
        torch.save({**content, "frames": _Hostile(marker)}, hostile)
        with pytest.raises(ArtefactError, match=r"hostile\.pt: refused: loading it would call posix\.system"):
            load_policy(hostile)
        assert not marker.exists()
        newer = tmp_path / "newer.pt"
        torch.save({**content, "format": 2}, newer)
        with pytest.raises(ArtefactError, match=r"newer\.pt: format 2 is newer than this torchrl-r2 reads"):
            load_policy(newer)
        wrong = tmp_path / "wrong.pt"
        content["weights"]["actor"] = {k: v[..., :1] for k, v in content["weights"]["actor"].items()}
        torch.save(content, wrong)
        with pytest.raises(ArtefactError, match=r"wrong\.pt: 'actor\..*' is float32 .*; the model expects float32"):
            load_policy(wrong)
