from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_r2.transforms import RandomShift


def _images(*leading, size=12, dtype=torch.uint8):
    gen = torch.Generator().manual_seed(0)
    return torch.randint(0, 256, (*leading, 3, size, size), generator=gen).to(dtype)


def _expected(image, offsets, pad):
    """Pad with replicate and crop at the given offsets, one image at a time."""
    out = torch.empty_like(image)
    flat, flat_out = image.reshape(-1, *image.shape[-3:]), out.reshape(-1, *image.shape[-3:])
    for n, (dy, dx) in enumerate(offsets.reshape(-1, 2).tolist()):
        padded = F.pad(flat[n : n + 1].float(), (pad,) * 4, mode="replicate")[0]
        flat_out[n] = padded[:, dy : dy + image.shape[-2], dx : dx + image.shape[-1]].to(image.dtype)
    return out


class TestRandomShift:
    @pytest.mark.parametrize("dtype", [torch.uint8, torch.float32])
    def test_matches_pad_and_crop(self, dtype):
        image = _images(4, 5, dtype=dtype)
        shift = RandomShift(pad=3, in_keys=["pixels"], generator=torch.Generator().manual_seed(1))
        out = shift(TensorDict({"pixels": image}, [4, 5]))["pixels"]
        offsets = torch.randint(0, 7, (4, 5, 2), generator=torch.Generator().manual_seed(1))
        assert out.dtype == dtype and out.shape == image.shape
        torch.testing.assert_close(out, _expected(image, offsets, 3))

    def test_same_shift_across_time(self):
        frame = _images(2, 1).expand(2, 6, 3, 12, 12).clone()
        out = RandomShift(pad=4, in_keys=["pixels"], same_across_time=True)(TensorDict({"pixels": frame}, [2, 6]))
        assert (out["pixels"] == out["pixels"][:, :1]).all()

    def test_offsets_vary_per_frame(self):
        frame = _images(1, 1).expand(1, 16, 3, 12, 12).clone()
        out = RandomShift(pad=4, in_keys=["pixels"])(TensorDict({"pixels": frame}, [1, 16]))["pixels"]
        assert not (out == out[:, :1]).all()

    def test_zero_pad_is_identity(self):
        image = _images(3)
        out = RandomShift(pad=0, in_keys=["pixels"])(TensorDict({"pixels": image.clone()}, [3]))
        torch.testing.assert_close(out["pixels"], image)

    def test_default_key_and_out_keys(self):
        td = TensorDict({"next": {"pixels": _images(2)}}, [2])
        out = RandomShift(pad=2, out_keys=[("next", "aug")])(td)
        assert ("next", "aug") in out.keys(True) and out["next", "pixels"].shape == out["next", "aug"].shape

    def test_as_replay_buffer_transform(self):
        buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(10), batch_size=4)
        buffer.extend(TensorDict({"pixels": _images(10)}, [10]))
        buffer.append_transform(RandomShift(pad=2, in_keys=["pixels"]))
        assert buffer.sample()["pixels"].shape == (4, 3, 12, 12)

    @pytest.mark.parametrize("pad", [-1, 1.5, True])
    def test_bad_pad(self, pad):
        with pytest.raises(ValueError, match="pad must be a non-negative int"):
            RandomShift(pad=pad)

    def test_needs_time_dim_when_same_across_time(self):
        with pytest.raises(ValueError, match="time dimension"):
            RandomShift(in_keys=["pixels"], same_across_time=True)(TensorDict({"pixels": _images()}, []))

    def test_bad_image_rank(self):
        with pytest.raises(ValueError, match=r"\[..., C, H, W\]"):
            RandomShift(in_keys=["x"])(TensorDict({"x": torch.zeros(4, 4)}, []))
