import pytest
import torch
from torchrl.modules import DreamerV3ImageEncoder

from torchrl_r2.modules import StrideTwoImageEncoder
from torchrl_r2.modules.rms_norm import use_fast_rms_norm


def _pair(**kwargs):
    torch.manual_seed(0)
    ours = StrideTwoImageEncoder(**kwargs)
    theirs = DreamerV3ImageEncoder(**kwargs)
    with torch.no_grad():
        for p in ours.parameters():
            p.add_(0.1 * torch.randn_like(p))  # norm scales away from 1
    theirs.load_state_dict(ours.state_dict())
    use_fast_rms_norm(ours)
    return ours, theirs


@pytest.mark.parametrize("uint8", [True, False])
def test_matches_torchrl_values_and_gradients(uint8):
    ours, theirs = _pair(in_channels=3, depth=4, mults=(1, 2, 2), kernel_size=5)
    assert ours.state_dict().keys() == theirs.state_dict().keys()
    generator = torch.Generator().manual_seed(1)
    image = torch.randint(0, 256, (2, 3, 3, 16, 16), dtype=torch.uint8, generator=generator)
    if not uint8:
        image = image.float() / 255.0
    out, ref = ours(image), theirs(image)
    assert out.shape == ref.shape == (2, 3, theirs.output_features((3, 16, 16)))
    torch.testing.assert_close(out, ref, rtol=1e-4, atol=1e-5)
    weights = torch.randn(out.shape, generator=generator)
    (out * weights).sum().backward()
    (ref * weights).sum().backward()
    for (name, p), q in zip(ours.named_parameters(), theirs.parameters()):
        torch.testing.assert_close(p.grad, q.grad, rtol=1e-3, atol=1e-4, msg=name)


def test_maps_are_channels_last():
    ours, _ = _pair(in_channels=3, depth=4, mults=(1, 2), kernel_size=3)
    layouts = []
    for module in ours.layers:
        module.register_forward_hook(lambda m, i, o: layouts.append(o.is_contiguous(memory_format=torch.channels_last)))
    ours(torch.randint(0, 256, (4, 3, 16, 16), dtype=torch.uint8))
    assert layouts and all(layouts)


def test_bad_input_names_the_shape():
    ours, _ = _pair(depth=4, mults=(1,), kernel_size=3)
    with pytest.raises(ValueError, match=r"\(\*batch, C, H, W\).*\(16, 16\)"):
        ours(torch.zeros(16, 16))
