"""Collection modes are registered by name; the run config and the Trainer accept a registered one."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
import torchrl  # noqa: E402,F401  (torchrl before dm_control)
from torchrl.collectors import Collector  # noqa: E402

from run_configs import state_loop_config  # noqa: E402
from torchrl_r2 import R2DreamerConfig  # noqa: E402
from torchrl_r2.training import RunConfig, Trainer  # noqa: E402
from torchrl_r2.training.collection_modes import (  # noqa: E402
    COLLECTION_MODES,
    CollectionMode,
    register_collection_mode,
)


@pytest.fixture
def counted_mode():
    built = []

    def build(make_env, policy, **kwargs):
        built.append(kwargs["frames_per_batch"])
        return Collector(make_env, policy, **kwargs)

    register_collection_mode(CollectionMode("sync_counted", build))
    yield built
    COLLECTION_MODES.unregister("sync_counted")


class TestCollectionModes:
    def test_the_built_in_modes(self):
        assert tuple(COLLECTION_MODES) == ("sync", "async")
        assert repr(COLLECTION_MODES) == "('sync', 'async')"
        assert COLLECTION_MODES.get("async").own_process and not COLLECTION_MODES.get("sync").own_process

    def test_the_async_collector_renders_with_one_llvmpipe_thread(self, monkeypatch):
        import torchrl_r2.training.collection_modes as modes

        started = {}
        monkeypatch.setattr(
            modes,
            "start_async_collector",
            lambda make_env, policy, **kwargs: started.update(make_env=make_env, kwargs=kwargs),
        )
        COLLECTION_MODES.get("async").build(lambda: os.environ.get("LP_NUM_THREADS"), None, frames_per_batch=4)
        factory = started["make_env"]
        assert isinstance(factory, modes.OneRenderThread) and started["kwargs"]["num_sub_threads"] == 1
        monkeypatch.delenv("LP_NUM_THREADS", raising=False)
        assert factory() is None  # the learner's process keeps llvmpipe's threads
        monkeypatch.setattr(modes.os, "getpid", lambda: factory.owner_pid + 1)
        assert factory() == "1"  # another process (the collector's, after unpickling)
        monkeypatch.setenv("LP_NUM_THREADS", "2")
        assert factory() == "2"  # the user's own value stays

    def test_a_registered_name_is_a_valid_train_collection(self, counted_mode):
        assert "sync_counted" in COLLECTION_MODES
        assert RunConfig.from_overrides({"train.collection": "sync_counted"}).train.collection == "sync_counted"
        with pytest.raises(ValueError, match="collection=.sync_counted. is already registered"):
            register_collection_mode(CollectionMode("sync_counted", Collector))

    def test_an_unknown_name_lists_the_registered_ones(self):
        with pytest.raises(ValueError, match=r"collection='later' is unknown; choose one of \('sync', 'async'\)"):
            RunConfig.from_overrides({"train.collection": "later"})
        with pytest.raises(ValueError, match="collection='later' is unknown"):
            COLLECTION_MODES.get("later")

    @pytest.mark.skipif(not __import__("importlib").util.find_spec("dm_control"), reason="needs dm_control")
    def test_the_trainer_collects_with_a_registered_mode(self, counted_mode, tmp_path):
        model = R2DreamerConfig(size="tiny", imagination_horizon=2, warmup_updates=0)
        train = state_loop_config(tmp_path, frames=40, final_episodes=1, logger="none", collection="sync_counted")
        summary = Trainer(model, train).run()
        assert counted_mode == [10] and summary["frames"] == 40 and summary["updates"] > 0
