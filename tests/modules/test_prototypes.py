from __future__ import annotations

import pytest
import torch

from torchrl_r2.modules import PrototypeHeads
from torchrl_r2.settings import DreamerProSettings


class TestPrototypeHeads:
    def test_shapes_and_12m_count(self):
        with torch.device("meta"):
            settings = DreamerProSettings()  # the paper's sizes
            heads = PrototypeHeads(
                embed_dim=1024,
                feature_dim=2560,
                num_prototypes=settings.num_prototypes,
                prototype_dim=settings.prototype_dim,
            )
        assert heads.prototypes.shape == (2500, 32)
        assert sum(p.numel() for p in heads.parameters()) == 2500 * 32 + (1024 + 1) * 32 + (2560 + 1) * 32

    def test_prototypes_start_and_return_to_unit_norm(self):
        heads = PrototypeHeads(embed_dim=4, feature_dim=6, num_prototypes=9, prototype_dim=5)
        torch.testing.assert_close(heads.prototypes.norm(dim=-1), torch.ones(9))
        with torch.no_grad():
            heads.prototypes.mul_(torch.arange(1.0, 10.0)[:, None])
        direction = heads.prototypes.detach() / heads.prototypes.detach().norm(dim=-1, keepdim=True)
        heads.normalize_prototypes_()
        torch.testing.assert_close(heads.prototypes.detach(), direction)
        assert heads.prototypes.requires_grad

    @pytest.mark.parametrize("field", ["embed_dim", "feature_dim", "num_prototypes", "prototype_dim"])
    def test_bad_sizes(self, field):
        kwargs = {"embed_dim": 4, "feature_dim": 6, "num_prototypes": 3, "prototype_dim": 2, field: 0}
        with pytest.raises(ValueError, match=f"{field} must be a positive int"):
            PrototypeHeads(**kwargs)
