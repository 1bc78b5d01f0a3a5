"""A policy file to share: the acting networks of a run (encoder, RSSM, actor) and their config, as plain data.

``python -m torchrl_r2.analysis.export RUN --out policy.pt`` (:mod:`torchrl_r2.analysis.export`)
writes it from a checkpoint; :func:`load_policy` turns it back into the recurrent TorchRL policy
the run acted with (:meth:`~torchrl_r2.DreamerNets.acting_policy`), for any collector.
The file is ``torch.save`` of ``{"kind": "torchrl_r2.policy", "format": 1, "config": {"model",
"env", "train", ...}, "observation_shape", "action_space": {"kind", "sizes"}, "frames", "weights":
{"encoder", "prior", "posterior", "actor": state dict}}`` (the config as
:func:`~torchrl_r2.training.run_config.saved_config` writes it): tensors and plain data, read with
``torch.load(weights_only=True)`` (nothing in it can run code), without the replay, the critic,
the world model's heads or the optimiser (about a third of a checkpoint's learner state at 12M).

The policy reads the observation (``"pixels"`` uint8 ``(3, H, W)``, or ``"observation"``),
``"state"``, ``"belief"``, ``"previous_action"`` and ``"is_init"``, and writes ``"action"``
(sampled under ``ExplorationType.RANDOM``, the mode under ``DETERMINISTIC``) and the next
recurrent entries. Its env needs the recurrent state's primer and an ``InitTracker``:
:func:`make_policy_env` builds the run's task that way.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict.nn import TensorDictSequential
from torchrl.envs import EnvBase

from torchrl_r2.agent import R2DreamerAgent
from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.modules.action_space import ActionSpace
from torchrl_r2.nets import DreamerNets
from torchrl_r2.training.run_config import RunConfig, saved_config
from torchrl_r2.training.safe_load import check_format, check_tensors, load_plain

__all__ = [
    "ACTING_NETWORKS",
    "POLICY_FORMAT",
    "load_policy",
    "make_policy_env",
    "read_policy_file",
    "write_policy_file",
]

#: The networks of :class:`~torchrl_r2.DreamerNets` the acting policy uses, saved in the file.
ACTING_NETWORKS = ("encoder", "prior", "posterior", "actor")
#: The policy file format this version writes.
POLICY_FORMAT = 1
_KIND = "torchrl_r2.policy"
_WHAT = "a torchrl-r2 policy file"


def write_policy_file(
    agent: R2DreamerAgent, model: R2DreamerConfig, train: RunConfig, out: str | Path, *, frames: int | None = None
) -> Path:
    """Write the acting networks of ``agent`` and the run's config to ``out``.

    Args:
        agent (R2DreamerAgent): The learner (its ``nets``).
        model (R2DreamerConfig): Its model config.
        train (RunConfig): The run's settings (the task and env options; :func:`make_policy_env`).
        out (str or Path): The file to write.
        frames (int, optional): The checkpoint's frame count, kept for the record. Defaults to ``None``.

    Returns:
        ``out`` as a Path.

    Examples:
        >>> import tempfile
        >>> from torchrl.data import OneHot
        >>> from torchrl_r2 import R2DreamerConfig, make_agent
        >>> from torchrl_r2.training import RunEnvSettings, RunConfig
        >>> agent = make_agent(R2DreamerConfig(size="tiny"), action_spec=OneHot(4))  # 64x64 pixels
        >>> out = f"{tempfile.mkdtemp()}/policy.pt"
        >>> config = RunConfig(env=RunEnvSettings(task="atari_pong"))
        >>> content = torch.load(write_policy_file(agent, agent.config, config, out), weights_only=True)
        >>> sorted(content["weights"]), content["action_space"], content["observation_shape"]
        (['actor', 'encoder', 'posterior', 'prior'], {'kind': 'one_hot', 'sizes': [4]}, [3, 64, 64])
    """
    nets = agent.nets
    space = nets.action_space
    content = {
        "kind": _KIND,
        "format": POLICY_FORMAT,
        "config": saved_config(model, train),
        "observation_shape": list(nets.observation_shape),
        "action_space": {"kind": space.kind, "sizes": list(space.sizes)},
        "frames": frames,
        "weights": {
            name: {k: v.detach().cpu() for k, v in getattr(nets, name).state_dict().items()} for name in ACTING_NETWORKS
        },
    }
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(content, out)
    return out


def read_policy_file(path: str | Path) -> dict:
    """The checked content of a policy file (see the module docstring), read without running code.

    Raises:
        FileNotFoundError: No file at ``path``.
        ArtefactError: Refused, damaged, not a policy file or of a newer format (names the file).
    """
    content = load_plain(path, what=_WHAT)
    check_format(content, path, kind=_KIND, formats=range(1, POLICY_FORMAT + 1), what=_WHAT)
    return content


def _configs(content: dict) -> tuple[R2DreamerConfig, RunConfig]:
    from torchrl_r2.analysis.runs import configs_from_saved

    return configs_from_saved(content["config"])


def load_policy(path: str | Path, *, device: torch.device | str = "cpu") -> TensorDictSequential:
    """The recurrent acting policy saved in a policy file, ready for a TorchRL collector.

    The global random state is left as it was (building the networks draws initial weights,
    then the file's replace them).

    Args:
        path (str or Path): A file :func:`write_policy_file` (``python -m
            torchrl_r2.analysis.export``) wrote.
        device (torch.device or str, optional): Where the networks go. Defaults to ``"cpu"``.

    Returns:
        The policy (:meth:`~torchrl_r2.DreamerNets.acting_policy`): keys as in the
        module docstring, ``action`` ``(*B, A)`` float32.

    Raises:
        ArtefactError: The file is refused, damaged, of another kind or format, or holds a tensor
            that does not fit the networks its config builds (the message names it).

    Examples:
        >>> import tempfile
        >>> from tensordict import TensorDict
        >>> from torchrl_r2 import R2DreamerConfig, make_agent
        >>> from torchrl_r2.training import RunEnvSettings, RunConfig
        >>> model = R2DreamerConfig(size="tiny")
        >>> agent = make_agent(model, action_dim=1, observation_shape=(5,))
        >>> config = RunConfig(env=RunEnvSettings(task="cartpole_balance", from_pixels=False))
        >>> path = write_policy_file(agent, model, config, tempfile.mkdtemp() + "/policy.pt")
        >>> policy = load_policy(path)
        >>> step = TensorDict({"observation": torch.zeros(5), "state": torch.zeros(128), "belief": torch.zeros(256),
        ...                    "previous_action": torch.zeros(1), "is_init": torch.ones(1, dtype=torch.bool)}, [])
        >>> policy(step)["action"].shape
        torch.Size([1])
    """
    content = read_policy_file(path)
    model, _ = _configs(content)
    space = content["action_space"]
    with torch.random.fork_rng(devices=[]):
        nets = DreamerNets(
            model,
            observation_shape=tuple(content["observation_shape"]),
            action_spec=ActionSpace(space["kind"], tuple(space["sizes"])).spec(),
        )
    weights = content["weights"]
    check_tensors(weights, {name: getattr(nets, name).state_dict() for name in ACTING_NETWORKS}, path)
    for name in ACTING_NETWORKS:
        getattr(nets, name).load_state_dict(weights[name])
    return nets.to(device).acting_policy()


def make_policy_env(path: str | Path, *, seed: int = 0) -> EnvBase:
    """The task a policy file was trained on, built as in its run, with the policy's recurrent-state primer.

    Args:
        path (str or Path): A policy file.
        seed (int, optional): The env's seed. Defaults to ``0``.

    Returns:
        A TorchRL env :func:`load_policy`'s policy acts in (needs the task's suite installed).
    """
    from torchrl_r2.training.run_env import make_run_env

    model, train = _configs(read_policy_file(path))
    return make_run_env(model, train, seed)
