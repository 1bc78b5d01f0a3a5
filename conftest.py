"""Collection rules for the whole repository (tests/ and the doctests of torchrl_r2/)."""

from __future__ import annotations

import importlib.util

# Meta-World is an optional extra: without it, its module's doctests cannot run
# (tests/envs/test_metaworld.py skips itself with pytest.importorskip).
collect_ignore = [] if importlib.util.find_spec("metaworld") else ["torchrl_r2/envs/metaworld.py"]
# Memory Maze likewise (the memorymaze extra; memory_maze only imports with the legacy gym package).
if not (importlib.util.find_spec("memory_maze") and importlib.util.find_spec("gym")):
    collect_ignore.append("torchrl_r2/envs/memory_maze.py")
# A method from outside the package registers itself when imported; only tests/test_toy_method.py imports it.
collect_ignore.append("tests/simclr_method.py")
