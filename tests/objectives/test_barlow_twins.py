from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_r2.objectives import BarlowTwinsLoss, barlow_twins_loss


class TestBarlowTwinsLossModule:
    def _td(self, **keys):
        return TensorDict({k: torch.randn(8, 4, 6) for k in keys.values()}, [8, 4])

    def test_output_matches_functional(self):
        td = self._td(a="projection", b="target")
        loss = BarlowTwinsLoss(redundancy_weight=0.1, eps=1e-3)
        out = loss(td)
        assert sorted(out.keys()) == ["invariance", "loss_barlow_twins", "redundancy"]
        expected = barlow_twins_loss(td["projection"], td["target"], redundancy_weight=0.1, eps=1e-3)
        torch.testing.assert_close(out["loss_barlow_twins"], expected)
        torch.testing.assert_close(out["invariance"] + 0.1 * out["redundancy"], expected)

    def test_set_keys_round_trip_and_nested(self):
        loss = BarlowTwinsLoss()
        assert loss.tensor_keys.projection == "projection"
        loss.set_keys(projection=("agent", "k"), target=("obs", "e"))
        assert loss.in_keys == [("agent", "k"), ("obs", "e")]
        td = TensorDict({("agent", "k"): torch.randn(16, 3), ("obs", "e"): torch.randn(16, 3)}, [16])
        assert loss(td)["loss_barlow_twins"].shape == torch.Size([])
        loss.set_keys(projection=None)
        assert loss.tensor_keys.projection == "projection"

    def test_unknown_key(self):
        with pytest.raises(ValueError):
            BarlowTwinsLoss().set_keys(embedding="x")

    def test_missing_key_is_named(self):
        td = TensorDict({"projection": torch.randn(8, 3)}, [8])
        with pytest.raises(KeyError, match="target key 'target' is missing"):
            BarlowTwinsLoss()(td)

    def test_gradients_and_diagnostics_detached(self):
        td = TensorDict(
            {
                "projection": torch.randn(32, 5, requires_grad=True),
                "target": torch.randn(32, 5, requires_grad=True),
            },
            [32],
        )
        out = BarlowTwinsLoss()(td)
        assert not out["invariance"].requires_grad and not out["redundancy"].requires_grad
        out["loss_barlow_twins"].backward()
        assert td["target"].grad is None
        assert td["projection"].grad.abs().sum() > 0

    def test_redundancy_weight_is_a_buffer(self):
        loss = BarlowTwinsLoss(redundancy_weight=0.2)
        state = loss.state_dict()
        assert float(state["redundancy_weight"]) == pytest.approx(0.2)
        other = BarlowTwinsLoss()
        other.load_state_dict(state)
        assert float(other.redundancy_weight) == pytest.approx(0.2)

    @pytest.mark.parametrize("kwargs", [{"redundancy_weight": -1.0}, {"eps": 0.0}])
    def test_bad_arguments(self, kwargs):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            BarlowTwinsLoss(**kwargs)
