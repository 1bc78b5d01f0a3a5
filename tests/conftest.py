"""Fixtures shared by the test files."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pytest

# Python processes that the tests start import this checkout's torchrl_r2, as the tests do (not
# another copy an editable install may point at).
_ROOT = str(Path(__file__).resolve().parents[1])
os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (_ROOT, os.environ.get("PYTHONPATH", "")) if p)


@pytest.fixture(scope="session")
def smoke_train_config() -> Callable:
    """``smoke_train_config(task, run_dir, **fields) -> RunConfig``: ``run_configs.SMOKE_RUN`` plus ``fields``."""
    from run_configs import SMOKE_RUN, train_config

    def make(task: str, run_dir: str | Path, **fields):
        return train_config(task=task, run_dir=str(run_dir), **{**SMOKE_RUN, **fields})

    return make


def _inductor_config_state() -> tuple[dict, set[str]]:
    """TorchInductor's config values and the entries that cannot be read (deleted)."""
    import torch._inductor.config as config  # loaded by the first test's torch.compile anyway

    values = config.get_config_copy()
    unreadable = set()
    for name in values:
        try:
            config.__getattr__(name)
        except AttributeError:
            unreadable.add(name)
    return values, unreadable


@pytest.fixture(autouse=True)
def inductor_config_unchanged(request):
    """Fail a test that leaves TorchInductor's global config changed: later tests would inherit it.

    A leak of this kind made the suite order-dependent (a patch undone with ``delattr`` hid
    ``cpp.cxx`` from every later test). Patch the config with ``torch._inductor.config.patch``.
    """
    before = _inductor_config_state()
    yield
    after = _inductor_config_state()
    changed = sorted(name for name in after[0] if before[0].get(name, after[0][name]) != after[0][name])
    hidden = sorted(after[1] - before[1])
    assert not changed and not hidden, (
        f"{request.node.nodeid} left torch._inductor.config changed: values of {changed}, "
        f"entries deleted {hidden}; patch it with torch._inductor.config.patch(...) instead"
    )


def _shared_fixture_group(item: pytest.Item) -> str | None:
    """The module's (or class's) node id if the test uses a fixture built once per module (or class)."""
    info = getattr(item, "_fixtureinfo", None)
    scopes = {
        defs[-1].scope for name in (info.names_closure if info else ()) if (defs := info.name2fixturedefs.get(name))
    }
    path, _, rest = item.nodeid.partition("::")
    if "module" in scopes or "package" in scopes:
        return path
    if "class" in scopes and "::" in rest:
        return f"{path}::{rest.split('::')[0]}"
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests that share a module- or class-scoped fixture run on one xdist worker, so it is built once.

    Without a group, ``--dist loadgroup`` spreads a module's tests over the workers and each worker
    builds the module's fixtures again: a short training run set up twice costs the suite its time.
    """
    for item in items:
        if item.get_closest_marker("xdist_group") is None and (group := _shared_fixture_group(item)):
            item.add_marker(pytest.mark.xdist_group(group))
