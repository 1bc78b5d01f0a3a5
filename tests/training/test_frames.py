"""Frame rows (the authors' replay layout), learner batches, slices across episodes, write-back."""

from __future__ import annotations

import random

import pytest
import torch
from tensordict import TensorDict

from torchrl_r2.training.frames import TRAJ_KEY, FrameStream, learner_batch
from torchrl_r2.training.replay import make_replay_buffer, sample_rows, stored_rows, write_back

A, Z = 2, 3  # action and latent sizes of the synthetic streams


def _ground_truth(envs: int, steps: int, seed: int) -> list[list[dict]]:
    """Per env, the authors' frame stream of ``steps`` transitions: random episode lengths and ends.

    Frame ``i`` of an episode of ``L`` transitions: ``obs`` (a unique id), ``reward`` (0 on the first),
    ``is_first``, ``done`` (on frame ``L``), ``terminated`` / ``truncated``, the ``action`` taken after it
    and the ``latent`` (both 0 on the last frame), ``episode``.
    """
    rng = random.Random(seed)
    streams, episode = [], 0
    for env in range(envs):
        frames, left = [], steps
        while left > 0:
            length = rng.randint(1, 7)
            terminal = rng.random() < 0.3
            for i in range(length + 1):
                last = i == length
                frames.append(
                    {
                        "obs": float(1000 * env + len(frames)),
                        "reward": 0.0 if i == 0 else float(rng.randint(1, 9)),
                        "is_first": i == 0,
                        "done": last,
                        "terminated": last and terminal,
                        "truncated": last and not terminal,
                        "action": [0.0] * A if last else [rng.uniform(-1, 1) for _ in range(A)],
                        "latent": [0.0] * Z if last else [rng.uniform(-1, 1) for _ in range(Z)],
                        "episode": episode,
                    }
                )
            episode += 1
            left -= length
        streams.append(frames)
    return streams


def _transitions(frames: list[dict]) -> list[dict]:
    """What a TorchRL collector records for these frames: one transition per frame that is not a last one."""
    return [{"root": frame, "next": frames[i + 1]} for i, frame in enumerate(frames[:-1]) if not frame["done"]]


def _batch(transitions: list[list[dict]], start: int, length: int) -> TensorDict:
    """Collector batch ``[N, length]`` of transitions ``start .. start + length`` of every env."""

    def column(fn, dtype=torch.float32):
        return torch.tensor([[fn(t) for t in env[start : start + length]] for env in transitions], dtype=dtype)

    flag = lambda part, name: column(lambda t: t[part][name], torch.bool).unsqueeze(-1)  # noqa: E731
    envs = len(transitions)
    return TensorDict(
        {
            "observation": column(lambda t: t["root"]["obs"]).unsqueeze(-1),
            "action": column(lambda t: t["root"]["action"]),
            "state": column(lambda t: t["root"]["latent"]),
            "belief": column(lambda t: t["root"]["latent"]) * 2,
            "is_init": flag("root", "is_first"),
            TRAJ_KEY: column(lambda t: t["root"]["episode"], torch.long),
            "next": {
                "observation": column(lambda t: t["next"]["obs"]).unsqueeze(-1),
                "reward": column(lambda t: t["next"]["reward"]).unsqueeze(-1),
                "done": flag("next", "done"),
                "terminated": flag("next", "terminated"),
                "truncated": flag("next", "truncated"),
            },
        },
        [envs, length],
    )


def _as_rows(frames: list[dict], stream: int) -> dict:
    """The frames as the columns FrameStream should write."""
    return {
        "observation": torch.tensor([[f["obs"]] for f in frames]),
        "reward": torch.tensor([[f["reward"]] for f in frames]),
        **{k: torch.tensor([[f[k]] for f in frames]) for k in ("is_first", "done", "terminated", "truncated")},
        "action": torch.tensor([f["action"] for f in frames]),
        "state": torch.tensor([f["latent"] for f in frames]),
        "belief": torch.tensor([f["latent"] for f in frames]) * 2,
        "episode": torch.tensor([f["episode"] for f in frames]),
        "stream": torch.full((len(frames),), stream),
        "step": torch.arange(len(frames)),
    }


def _written(stream: FrameStream, transitions, steps: int, length: int) -> TensorDict:
    return torch.cat([stream(_batch(transitions, start, length)) for start in range(0, steps, length)])


class TestFrameStream:
    @pytest.mark.parametrize("length", [1, 3, 10])
    def test_rebuilds_the_authors_stream_from_collector_batches(self, length):
        envs, steps = 3, 30
        truth = _ground_truth(envs, steps + 10, seed=length)
        transitions = [_transitions(frames)[:steps] for frames in truth]
        stream = FrameStream(envs, "observation")
        rows = _written(stream, transitions, steps, length)
        for env, frames in enumerate(truth):
            mine = rows[rows["stream"] == env]
            # Everything up to the root frame of the last transition; its next frame is written if it
            # ends the episode, else pending until the next batch shows what follows it.
            newest = transitions[env][-1]["next"]
            end = frames.index(newest) + 1 if newest["done"] else frames.index(newest)
            expected = _as_rows(frames[:end], env)
            for key, value in expected.items():
                torch.testing.assert_close(mine[key], value.to(mine[key].dtype), msg=f"env {env}: {key}")
            assert bool(stream.pending["open"][env]) != newest["done"]
            if not newest["done"]:
                assert stream.pending["observation"][env].item() == newest["obs"]
        assert torch.equal(stream.steps, torch.bincount(rows["stream"], minlength=envs))

    def test_a_resumed_run_closes_open_episodes_with_their_newest_frame(self):
        truth = _ground_truth(2, 20, seed=3)
        transitions = [_transitions(frames) for frames in truth]
        first = FrameStream(2, "observation")
        _written(first, [t[:5] for t in transitions], 5, 5)
        open_episodes = first.pending["open"].clone()
        assert open_episodes.any()
        resumed = FrameStream(2, "observation")
        resumed.load_state_dict(first.state_dict())
        # After a resume the collector starts a new episode in every env.
        fresh = _batch([_transitions(_ground_truth(1, 3, seed=7 + env)[0]) for env in range(2)], 0, 2)
        fresh.set(TRAJ_KEY, fresh.get(TRAJ_KEY) + 100)
        rows = resumed(fresh)
        for env in range(2):
            mine = rows[rows["stream"] == env]
            assert mine["step"][0] == first.steps[env]
            if open_episodes[env]:
                closed = transitions[env][4]["next"]
                assert mine["done"][0] and mine["truncated"][0] and not mine["terminated"][0]
                assert mine["observation"][0].item() == closed["obs"] and mine["reward"][0].item() == closed["reward"]
                assert mine["episode"][0] == closed["episode"] and not mine["action"][0].any()
                mine = mine[1:]
            assert mine["is_first"][0] and mine["reward"][0] == 0 and mine["episode"][0] >= 100

    def test_checks_the_batch(self):
        with pytest.raises(ValueError, match=r"\[num_envs=2, t\] batch; got \[3, 4\]"):
            FrameStream(2, "observation")(TensorDict({}, [3, 4]))
        with pytest.raises(ValueError, match="2 envs, this one 3"):
            FrameStream(3, "observation").load_state_dict(FrameStream(2, "observation").state_dict())


class TestLearnerBatch:
    def _rows(self):
        frames = _ground_truth(1, 12, seed=5)[0][:9]
        return TensorDict(_as_rows(frames, 0), [9]).unsqueeze(0), frames

    def test_row_t_steps_from_frame_t_into_frame_t_plus_1(self):
        rows, frames = self._rows()
        batch = learner_batch(rows, "observation")
        assert batch.batch_size == (1, 8)
        assert torch.equal(batch["state"], rows["state"][:, :-1]) and torch.equal(
            batch["action"], rows["action"][:, :-1]
        )
        for key in ("observation", "reward", "done", "terminated", "truncated"):
            assert torch.equal(batch["next", key], rows[key][:, 1:])
        # encode (the authors'): the step into a first frame restarts; it predicts reward 0 and continues
        first = torch.tensor([f["is_first"] for f in frames[1:]])
        assert first.any() and torch.equal(batch["is_init"].reshape(-1), first)
        assert (batch["next", "reward"].reshape(-1)[first] == 0).all()
        assert not batch["next", "terminated"].reshape(-1)[first].any()
        assert batch["state"].data_ptr() == rows["state"].data_ptr()  # a view, no copy

    def test_torchrl_convention_restarts_after_the_first_frame(self):
        rows, frames = self._rows()
        batch = learner_batch(rows, "observation", "torchrl")
        assert torch.equal(batch["is_init"].reshape(-1), torch.tensor([f["is_first"] for f in frames[:-1]]))

    def test_bad_arguments(self):
        rows, _ = self._rows()
        with pytest.raises(ValueError, match="episode_starts='zero' is unknown"):
            learner_batch(rows, "observation", "zero")
        with pytest.raises(ValueError, match=r"\[B, T \+ 1\] rows with T >= 2; got batch_size \[1, 2\]"):
            learner_batch(rows[:, :2], "observation")


ON_DEVICES = ["cpu", pytest.param("cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA"))]


class TestReplaySlices:
    def _buffer(self, slices: str, slice_length: int = 6, device: str = "cpu"):
        truth = _ground_truth(3, 80, seed=11)
        transitions = [_transitions(frames)[:80] for frames in truth]
        buffer = make_replay_buffer(10_000, slice_length, slices=slices, device=device)
        stream = FrameStream(3, "observation")
        for start in range(0, 80, 4):  # rows of the three envs interleave in storage
            buffer.extend(stream(_batch(transitions, start, 4)))
        return buffer

    def test_stream_slices_follow_one_env_and_cross_episode_ends(self):
        torch.manual_seed(0)
        rows, index = sample_rows(self._buffer("stream"), 256, 6)
        assert rows.batch_size == (256, 6) and index.shape == (256, 6)
        assert (rows["stream"] == rows["stream"][:, :1]).all()
        assert (rows["step"][:, 1:] - rows["step"][:, :-1] == 1).all()
        change = rows["episode"][:, 1:] != rows["episode"][:, :-1]
        assert change.any()  # across episode ends, from a last frame into a first one
        assert rows["is_first"][:, 1:][change].all() and rows["done"][:, :-1][change].all()
        assert torch.equal(stored_rows(self._buffer("stream"))["observation"][index], rows["observation"])

    def test_episode_slices_stay_in_one_episode(self):
        torch.manual_seed(0)
        rows, _ = sample_rows(self._buffer("episode", slice_length=3), 256, 3)
        assert (rows["episode"] == rows["episode"][:, :1]).all()
        assert (rows["step"][:, 1:] - rows["step"][:, :-1] == 1).all()
        assert not rows["is_first"][:, 1:].any() and not rows["done"][:, :-1].any()

    @pytest.mark.parametrize("device", ON_DEVICES)
    def test_replay_on_the_learner_device_serves_the_same_slices(self, device):
        torch.manual_seed(0)
        cpu_rows, cpu_index = sample_rows(self._buffer("stream"), 64, 6)
        buffer = self._buffer("stream", device=device)
        assert buffer.storage.device.type == device
        torch.manual_seed(0)
        rows, index = sample_rows(buffer, 64, 6)
        assert rows.device.type == device and rows["observation"].dtype == cpu_rows["observation"].dtype
        assert (rows["stream"] == rows["stream"][:, :1]).all()
        assert (rows["step"][:, 1:] - rows["step"][:, :-1] == 1).all()
        batch = learner_batch(rows, "observation")
        batch.set(
            "replay_context",
            TensorDict({"state": torch.ones(64, 5, Z), "belief": torch.ones(64, 5, Z)}, [64, 5], device=device),
        )
        write_back(buffer, batch, index)
        assert (stored_rows(buffer)["belief"][index[:, 1:].reshape(-1)] == 1).all()

    def test_a_memory_mapped_replay_stays_on_the_cpu(self, tmp_path):
        with pytest.raises(ValueError, match="memory-mapped replay lives on disk: device must be 'cpu', got 'cuda'"):
            make_replay_buffer(10, 3, memmap_dir=tmp_path, device="cuda")

    def test_unknown_slices(self):
        with pytest.raises(ValueError, match="slices='frames' is unknown"):
            make_replay_buffer(10, 3, slices="frames")

    def test_write_back_stores_each_posterior_with_its_frame(self):
        buffer = self._buffer("stream")
        torch.manual_seed(1)
        rows, index = sample_rows(buffer, 4, 6)
        batch = learner_batch(rows, "observation")
        context = TensorDict({"state": torch.randn(4, 5, Z), "belief": torch.randn(4, 5, Z)}, [4, 5])
        batch.set("replay_context", context)
        untouched = stored_rows(buffer)["state"][index[:, 0]].clone()
        write_back(buffer, batch, index)
        stored = stored_rows(buffer)
        last = {int(i): (b, t) for b in range(4) for t, i in enumerate(index[b, 1:].tolist())}  # last write wins
        for slot, (b, t) in last.items():
            assert torch.equal(stored["belief"][slot], context["belief"][b, t])
        others = [b for b in range(4) if int(index[b, 0]) not in last]
        assert torch.equal(stored["state"][index[others, 0]], untouched[others])
        # The sampler still serves the same streams: a write-back is not a write of rows.
        again, _ = sample_rows(buffer, 8, 6)
        assert (again["step"][:, 1:] - again["step"][:, :-1] == 1).all()
