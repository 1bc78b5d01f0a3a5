"""Replay rows as the authors store them: one row per observed frame, one stream per env.

A TorchRL collector returns *transitions*: row ``t`` holds the observation
``o_t``, the action ``a_t`` and the policy's posterior after ``o_t`` at its root,
and ``o_{t+1}``, its reward and the end flags under ``"next"``. An episode's first
frame then only appears at a root (it is never a ``"next"`` observation) and its
last frame only under ``"next"``. The authors' replay instead keeps every frame
once, in order, per env: the first frame of an episode (reward 0), every later
one, and the last one (action and latent zero). :class:`FrameStream` turns
collector batches into such rows, and :func:`learner_batch` turns ``T + 1``
consecutive rows back into the learner's ``[B, T]`` transition batch, so the
training rollout encodes the first frame of an episode from a zero state, as
acting does.

Row schema (one frame; ``O`` is the observation key, ``"pixels"`` or
``"observation"``):

=================  ==============  ==================================================
key                shape, dtype    meaning
=================  ==============  ==================================================
``O``              obs, as given   the frame
``"reward"``       (1,) float32    reward received on arriving at the frame (0 first)
``"is_first"``     (1,) bool       the frame starts an episode
``"done"``         (1,) bool       the frame ends an episode (``is_last``)
``"terminated"``   (1,) bool       ... by a terminal state (continue target 0)
``"truncated"``    (1,) bool       ... by a time limit, an env fault or a restart
``"action"``       (A,) float32    action taken after the frame (0 on last frames)
``"state"``        (S*K,) float32  posterior after the frame: acting-time, or the
                                   training-time one written back (0 on last frames)
``"belief"``       (D,) float32    the same for the deterministic state
``"stream"``       () int64        the env column the frame came from
``"step"``         () int64        position in its stream (0, 1, 2, ...)
``"episode"``      () int64        episode id, unique over the run
=================  ==============  ==================================================
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

__all__ = ["EPISODE_STARTS", "FRAME_KEYS", "FrameStream", "TRAJ_KEY", "learner_batch"]

#: The collector's episode ids (``torchrl.collectors``); the Trainer offsets them to stay unique after a resume.
TRAJ_KEY = ("collector", "traj_ids")
#: Flags of a frame row besides the observation.
FRAME_KEYS = (
    "reward",
    "is_first",
    "done",
    "terminated",
    "truncated",
    "action",
    "state",
    "belief",
    "stream",
    "step",
    "episode",
)
#: ``learner_batch(episode_starts=...)`` values.
EPISODE_STARTS = ("encode", "torchrl")

_ENDS = ("done", "terminated", "truncated")


class FrameStream:
    """Turn collector transitions ``[N, t]`` into frame rows (see the module docstring).

    The newest frame of each env (the ``"next"`` observation of its last
    transition) becomes a row when the next batch shows what came after it: the
    action taken there, or an episode end. So each call writes, per env, a first
    frame at every episode start, one row per transition's root frame, and a last
    frame at every ``done``. A batch whose env restarts an episode without having
    ended the previous one (after a resume the collector starts afresh) first
    closes that episode with its newest frame as a *truncated* last frame, so no
    frame is lost and no slice runs across the restart.

    Args:
        num_envs (int): Envs ``N`` of the collector (streams).
        observation_key (str): ``"pixels"`` or ``"observation"``.

    Attributes:
        steps (torch.Tensor): ``(N,)`` int64, rows written per stream so far.
        pending (TensorDict or None): ``[N]`` the newest frame of each env and
            whether it is still open (``"open"``); saved by :meth:`state_dict`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> stream = FrameStream(1, "observation")
        >>> flags = lambda *values: torch.tensor(values).reshape(1, -1, 1)
        >>> data = TensorDict({  # one env, 3 transitions; the episode ends at the 2nd
        ...     "observation": torch.arange(3.0).reshape(1, 3, 1), "action": torch.ones(1, 3, 1),
        ...     "state": torch.zeros(1, 3, 2), "belief": torch.zeros(1, 3, 2),
        ...     "is_init": flags(True, False, True), ("collector", "traj_ids"): torch.tensor([[0, 0, 1]]),
        ...     "next": {"observation": torch.tensor([[[1.0], [9.0], [5.0]]]), "reward": flags(1.0, 2.0, 3.0),
        ...              "done": flags(False, True, False), "terminated": flags(False, True, False),
        ...              "truncated": flags(False, False, False)}}, [1, 3])
        >>> rows = stream(data)
        >>> rows["observation"].squeeze(-1).tolist(), rows["reward"].squeeze(-1).tolist()
        ([0.0, 1.0, 9.0, 2.0], [0.0, 1.0, 2.0, 0.0])
        >>> rows["is_first"].squeeze(-1).tolist(), rows["done"].squeeze(-1).tolist()
        ([True, False, False, True], [False, False, True, False])
        >>> rows["step"].tolist(), rows["episode"].tolist(), stream.pending["observation"].tolist()
        ([0, 1, 2, 3], [0, 0, 0, 1], [[5.0]])
    """

    def __init__(self, num_envs: int, observation_key: str):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}.")
        self.num_envs = num_envs
        self.observation_key = observation_key
        self.steps = torch.zeros(num_envs, dtype=torch.long)
        self.pending: TensorDict | None = None

    def input_keys(self) -> list:
        """The collector entries :meth:`__call__` reads."""
        key = self.observation_key
        return [
            key,
            "action",
            "state",
            "belief",
            "is_init",
            TRAJ_KEY,
            ("next", key),
            *(("next", k) for k in ("reward", *_ENDS)),
        ]

    def __call__(self, data: TensorDictBase) -> TensorDict:
        """Return the frame rows of ``data`` (``[N, t]`` transitions), env by env in time order.

        Args:
            data (TensorDictBase): A collector batch with :meth:`input_keys`,
                batch size ``[N, t]``; ``TRAJ_KEY`` already offset to run-unique ids.

        Returns:
            A ``[M]`` TensorDict of frame rows (``M >= N * t``), ready for ``buffer.extend``.
        """
        if data.batch_dims != 2 or data.batch_size[0] != self.num_envs:
            raise ValueError(f"FrameStream expects a [num_envs={self.num_envs}, t] batch; got {list(data.batch_size)}.")
        envs, length = data.batch_size
        # (N, t) flags of the transitions
        is_init = data.get("is_init").reshape(envs, length)
        done = data.get(("next", "done")).reshape(envs, length)
        pending = self._closed_pending(data) if self.pending is None else self.pending
        # (N, t): was the frame before each transition's root frame left open (not ended)?
        previous_open = torch.cat([pending.get("open").reshape(envs, 1), ~done[:, :-1]], 1)
        # An episode restarted before the previous one ended: close it as truncated first.
        cut = is_init & previous_open
        zeros = {name: torch.zeros_like(data.get(name)) for name in ("action", "state", "belief")}
        rows = self._interleave(
            self._roots(data, pending, is_init),
            self._lasts(data, zeros),
            self._cut_rows(pending, data, zeros),
            cut,
            done,
        )
        self.pending = self._open_frames(data, done)
        return rows

    def _roots(self, data: TensorDictBase, pending: TensorDict, is_init: torch.Tensor) -> TensorDict:
        """``[N, t]`` root rows: each transition's frame, the reward of arriving there, its action and latents."""
        envs, length = data.batch_size
        nxt = data.get("next")
        # (N, t) the reward of arriving at each root frame (0 on episode starts)
        previous_reward = torch.cat([pending.get("reward").reshape(envs, 1, 1), nxt.get("reward")[:, :-1]], 1)
        false = torch.zeros(envs, length, 1, dtype=torch.bool)
        return TensorDict(
            {
                self.observation_key: data.get(self.observation_key),
                "reward": torch.where(is_init.unsqueeze(-1), 0, previous_reward).to(torch.float32),
                "is_first": is_init.unsqueeze(-1).clone(),
                "done": false,
                "terminated": false,
                "truncated": false,
                "action": data.get("action"),
                "state": data.get("state"),
                "belief": data.get("belief"),
                "episode": data.get(TRAJ_KEY).reshape(envs, length),
            },
            [envs, length],
        )

    def _lasts(self, data: TensorDictBase, zeros: dict) -> TensorDict:
        """``[N, t]`` last-frame rows: the frame each transition arrives at, its reward and end flags."""
        envs, length = data.batch_size
        nxt = data.get("next")
        return TensorDict(
            {
                self.observation_key: nxt.get(self.observation_key),
                "reward": nxt.get("reward").to(torch.float32),
                "is_first": torch.zeros(envs, length, 1, dtype=torch.bool),
                **{name: nxt.get(name).reshape(envs, length, 1) for name in _ENDS},
                **zeros,
                "episode": data.get(TRAJ_KEY).reshape(envs, length),
            },
            [envs, length],
        )

    def _interleave(
        self, roots: TensorDict, lasts: TensorDict, before: TensorDict, cut: torch.Tensor, done: torch.Tensor
    ) -> TensorDict:
        """The rows env by env in time order, numbered by stream and step.

        Per transition: [a cut last frame] [its root frame] [a last frame when done].
        """
        envs = roots.batch_size[0]
        counts = cut.long() + 1 + done.long()
        # (N, t) first output slot of each transition, env-major
        start = counts.reshape(-1).cumsum(0).reshape(roots.batch_size) - counts
        total = int(counts.sum())
        rows = roots[0, 0].expand(total).clone()
        root_slot = start + cut.long()
        rows[root_slot.reshape(-1)] = roots.reshape(-1)
        rows[(root_slot + 1)[done]] = lasts[done]
        rows[start[cut]] = before[cut]
        # (N + 1,) first slot of each env's rows; streams and steps follow from them
        per_env = counts.sum(1)
        offsets = torch.cat([per_env.new_zeros(1), per_env.cumsum(0)])
        stream = torch.repeat_interleave(torch.arange(envs), per_env)
        rows.set("stream", stream)
        rows.set("step", self.steps[stream] + torch.arange(total) - offsets[stream])
        self.steps += per_env
        return rows

    def _open_frames(self, data: TensorDictBase, done: torch.Tensor) -> TensorDict:
        """Each env's last frame of the batch: its reward and episode, and whether it is still open."""
        nxt, last = data.get("next"), data.batch_size[1] - 1
        return TensorDict(
            {
                self.observation_key: nxt.get(self.observation_key)[:, last].clone(),
                "reward": nxt.get("reward")[:, last].to(torch.float32).clone(),
                "episode": data.get(TRAJ_KEY).reshape(data.batch_size)[:, last].clone(),
                "open": ~done[:, last],
            },
            [data.batch_size[0]],
        )

    def _closed_pending(self, data: TensorDictBase) -> TensorDict:
        """No frame open yet (a fresh run): the first batch starts every env's stream."""
        envs = self.num_envs
        key = self.observation_key
        return TensorDict(
            {
                key: torch.zeros_like(data.get(key)[:, 0]),
                "reward": torch.zeros(envs, 1),
                "episode": torch.zeros(envs, dtype=torch.long),
                "open": torch.zeros(envs, dtype=torch.bool),
            },
            [envs],
        )

    def _cut_rows(self, pending: TensorDict, data: TensorDictBase, zeros: dict) -> TensorDict:
        """``[N, t]`` truncated last frames from the frame before each transition (used where cut)."""
        key, (envs, length) = self.observation_key, data.batch_size
        nxt = data.get("next")
        frames = torch.cat([pending.get(key).unsqueeze(1), nxt.get(key)[:, :-1]], 1)
        reward = torch.cat([pending.get("reward").reshape(envs, 1, 1), nxt.get("reward")[:, :-1]], 1)
        episode = data.get(TRAJ_KEY).reshape(envs, length)
        episode = torch.cat([pending.get("episode").reshape(envs, 1), episode[:, :-1]], 1)
        true = torch.ones(envs, length, 1, dtype=torch.bool)
        return TensorDict(
            {
                key: frames,
                "reward": reward.to(torch.float32),
                "is_first": ~true,
                "done": true,
                "terminated": ~true,
                "truncated": true,
                **zeros,
                "episode": episode,
            },
            [envs, length],
        )

    def state_dict(self) -> dict:
        """Per-stream row counts and each env's newest, not yet written, frame."""
        return {"steps": self.steps.clone(), "pending": None if self.pending is None else self.pending.to_dict()}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` output (the env count must match)."""
        steps = state["steps"]
        if steps.shape != (self.num_envs,):
            raise ValueError(f"the saved stream has {steps.numel()} envs, this one {self.num_envs}.")
        self.steps = steps.clone()
        pending = state["pending"]
        self.pending = None if pending is None else TensorDict(pending, [self.num_envs])


def learner_batch(rows: TensorDictBase, observation_key: str, episode_starts: str = "encode") -> TensorDict:
    """Turn ``[B, T + 1]`` consecutive frame rows into the learner's ``[B, T]`` transition batch.

    Batch row ``t`` starts from the latent and action stored with frame ``t``
    and predicts frame ``t + 1``: ``state``, ``belief``, ``action`` come from rows
    ``0 .. T-1``; ``("next", O)``, ``reward``, ``done``, ``terminated``,
    ``truncated`` from rows ``1 .. T``. Row 0 of each slice is context only, as in
    the authors' code. ``is_init`` marks the steps whose inputs the RSSM rollout
    zeroes (``torchrl.modules.RSSMRolloutV3``):

    - ``"encode"`` (the authors'): the step *into* an episode's first frame. The
      first frame is encoded from a zero state and the episode's first action is
      used, exactly as the acting policy does.
    - ``"torchrl"``: the step *out of* an episode's first frame (TorchRL's
      transition convention): that frame is never encoded and its action is
      dropped. Only meaningful when slices stay within one episode.

    The tensors are views of ``rows`` (no copy).

    Args:
        rows (TensorDictBase): ``[B, T + 1]`` rows of one stream each
            (:class:`FrameStream` schema).
        observation_key (str): ``"pixels"`` or ``"observation"``.
        episode_starts (str, optional): One of :data:`EPISODE_STARTS`.
            Defaults to ``"encode"``.

    Returns:
        ``[B, T]`` TensorDict with ``state``, ``belief``, ``action``, ``is_init`` and
        ``("next", O / reward / done / terminated / truncated)``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> rows = TensorDict({"observation": torch.arange(4.0).reshape(1, 4, 1), "action": torch.ones(1, 4, 1),
        ...     "state": torch.zeros(1, 4, 2), "belief": torch.zeros(1, 4, 2), "reward": torch.zeros(1, 4, 1),
        ...     "is_first": torch.tensor([[[False], [False], [True], [False]]]),
        ...     "done": torch.tensor([[[False], [True], [False], [False]]]),
        ...     "terminated": torch.zeros(1, 4, 1, dtype=torch.bool),
        ...     "truncated": torch.tensor([[[False], [True], [False], [False]]])}, [1, 4])
        >>> batch = learner_batch(rows, "observation")
        >>> batch["next", "observation"].squeeze(-1).tolist(), batch["is_init"].squeeze(-1).tolist()
        ([[1.0, 2.0, 3.0]], [[False, True, False]])
    """
    if episode_starts not in EPISODE_STARTS:
        raise ValueError(f"episode_starts={episode_starts!r} is unknown; choose one of {EPISODE_STARTS}.")
    if rows.batch_dims != 2 or rows.batch_size[1] < 3:
        raise ValueError(f"learner_batch needs [B, T + 1] rows with T >= 2; got batch_size {list(rows.batch_size)}.")
    before, after = slice(None, -1), slice(1, None)
    first = rows.get("is_first")
    return TensorDict(
        {
            "state": rows.get("state")[:, before],
            "belief": rows.get("belief")[:, before],
            "action": rows.get("action")[:, before],
            "is_init": first[:, after] if episode_starts == "encode" else first[:, before],
            "next": {
                observation_key: rows.get(observation_key)[:, after],
                **{name: rows.get(name)[:, after] for name in ("reward", *_ENDS)},
            },
        },
        [rows.batch_size[0], rows.batch_size[1] - 1],
        device=rows.device,
    )
