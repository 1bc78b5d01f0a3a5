"""Export a run's acting policy to one shareable file: ``python -m torchrl_r2.analysis.export RUN --out policy.pt``.

``RUN`` is a run directory (its newest checkpoint) or a checkpoint directory. The file holds
the encoder, the RSSM and the actor with the run's config, as plain data
(:mod:`torchrl_r2.analysis.policy_file`); :func:`~torchrl_r2.analysis.policy_file.load_policy`
loads it back with ``torch.load(weights_only=True)``, without the replay.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

import torchrl  # noqa: E402,F401  (torchrl before dm_control)

from torchrl_r2.analysis.policy_file import write_policy_file  # noqa: E402

__all__ = ["export_policy", "main"]


def export_policy(run: str | Path, out: str | Path) -> Path:
    """Write the policy of ``run``'s newest (or the named) checkpoint to ``out``.

    Args:
        run (str or Path): A run directory or a checkpoint directory.
        out (str or Path): The policy file to write.

    Returns:
        ``out`` as a Path.

    Examples:
        >>> import inspect
        >>> list(inspect.signature(export_policy).parameters)
        ['run', 'out']
    """
    from torchrl_r2.analysis.runs import load_agent
    from torchrl_r2.training.checkpoint import checkpoint_order, resolve_checkpoint

    checkpoint = resolve_checkpoint(run)
    agent, model, train = load_agent(checkpoint)
    order = checkpoint_order(checkpoint)
    return write_policy_file(agent, model, train, out, frames=order[0] if order else None)


def main(argv: Sequence[str] | None = None) -> Path:
    """The command line (``--help``); returns the file written."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="a run directory or a checkpoint directory")
    parser.add_argument("--out", default="policy.pt", help="the policy file to write (default: policy.pt)")
    args = parser.parse_args(argv)
    path = export_policy(args.run, args.out)
    print(f"wrote {path} ({path.stat().st_size / 2**20:.1f} MiB)")
    return path


if __name__ == "__main__":
    main()
