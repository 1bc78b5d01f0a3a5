"""Occlusion saliency of the policy (Greydanus et al., 2018), the paper's qualitative analysis.

Greydanus et al., "Visualizing and Understanding Atari Agents" (ICML 2018,
https://arxiv.org/abs/1711.00138) perturb the frame ``I`` around a pixel
``(i, j)`` by blending it with a blurred copy of itself under a Gaussian mask,

.. code-block:: text

    M_ij(x, y) = exp(-((y - i)^2 + (x - j)^2) / (2 sigma^2))         (peak 1 at (i, j))
    I'_ij      = I * (1 - M_ij) + blur(I, blur_sigma) * M_ij
    S(i, j)    = 0.5 * || pi(I) - pi(I'_ij) ||^2

on a grid of centres every ``stride`` pixels (their stride 5, mask sigma 5 and
blur sigma 3), and upsample ``S`` to the frame. The paper computes the map on the
first frame of an episode of DMC-Subtle Reacher (section ``sec:analysis_latent``).

Here ``pi`` is the continuous actor's mode ``tanh(mu)``. The acting policy is
recurrent, so :class:`~torchrl_r2.analysis.policy.FirstStepPolicy` feeds the
perturbed first frame through the encoder and one posterior step from the reset
state, exactly as the collector's policy does at ``is_init``, except that the
sampled categorical latent is replaced by a deterministic one (a sample would
make ``S`` noise).

Run ``python -m torchrl_r2.analysis.saliency RUN_DIR [RUN_DIR ...] --out saliency.png``
for a grid of maps: one column per run (or checkpoint), one row per env seed.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from torchrl_r2.analysis.policy import LATENTS, FirstStepPolicy

__all__ = [
    "gaussian_blur",
    "gaussian_masks",
    "occlusion_centres",
    "occlusion_saliency",
    "overlay",
    "upsample_saliency",
    "main",
]

log = logging.getLogger(__name__)


def occlusion_centres(height: int, width: int, stride: int = 5) -> torch.Tensor:
    """Return the grid of mask centres ``(i, j)``, ``i`` in ``range(0, height, stride)``.

    Args:
        height (int): Frame height ``H``.
        width (int): Frame width ``W``.
        stride (int, optional): Grid step in pixels. Defaults to ``5`` (Greydanus et al.).

    Returns:
        ``(M, 2)`` float tensor of ``(row, column)`` centres, row-major, with
        ``M = ceil(H / stride) * ceil(W / stride)``.

    Examples:
        >>> occlusion_centres(6, 4, stride=3).tolist()
        [[0.0, 0.0], [0.0, 3.0], [3.0, 0.0], [3.0, 3.0]]
    """
    for name, value in (("height", height), ("width", width), ("stride", stride)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}.")
    rows = torch.arange(0, height, stride, dtype=torch.float32)
    columns = torch.arange(0, width, stride, dtype=torch.float32)
    # (Gh, Gw, 2) -> (M, 2)
    return torch.stack(torch.meshgrid(rows, columns, indexing="ij"), -1).reshape(-1, 2)


def gaussian_masks(centres: torch.Tensor, height: int, width: int, sigma: float = 5.0) -> torch.Tensor:
    """Return one Gaussian occlusion mask per centre, normalised to a peak of 1.

    ``M(y, x) = exp(-((y - i)^2 + (x - j)^2) / (2 sigma^2))``: the value is 1 at
    the centre and the mask is ``2 pi sigma^2`` times a normalised Gaussian density
    (Greydanus et al. divide their blurred disc by its maximum in the same way).

    Args:
        centres (Tensor): ``(M, 2)`` ``(row, column)`` centres.
        height (int): ``H``.
        width (int): ``W``.
        sigma (float, optional): Standard deviation in pixels. Defaults to ``5.0``.

    Returns:
        ``(M, H, W)`` masks in ``(0, 1]``, on the device and dtype of ``centres``.

    Examples:
        >>> masks = gaussian_masks(torch.tensor([[1.0, 2.0]]), 3, 5, sigma=1.0)
        >>> masks.shape, masks[0, 1, 2].item(), round(masks[0, 1, 3].item(), 4)
        (torch.Size([1, 3, 5]), 1.0, 0.6065)
    """
    if centres.dim() != 2 or centres.shape[-1] != 2:
        raise ValueError(f"centres must have shape (M, 2), got {tuple(centres.shape)}.")
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0, got {sigma}.")
    rows = torch.arange(height, dtype=centres.dtype, device=centres.device)
    columns = torch.arange(width, dtype=centres.dtype, device=centres.device)
    # (M, H), (M, W): the Gaussian is separable
    row_term = torch.exp(-((rows - centres[:, :1]) ** 2) / (2 * sigma**2))
    column_term = torch.exp(-((columns - centres[:, 1:]) ** 2) / (2 * sigma**2))
    # (M, H, W)
    return row_term[:, :, None] * column_term[:, None, :]


def gaussian_blur(image: torch.Tensor, sigma: float = 3.0) -> torch.Tensor:
    """Blur ``(..., H, W)`` images with a separable Gaussian (edges replicated).

    The kernel is cut at ``4 sigma`` (scipy's default) and normalised to sum 1.

    Args:
        image (Tensor): Float ``(..., H, W)``.
        sigma (float, optional): Standard deviation in pixels. Defaults to ``3.0``
            (Greydanus et al.).

    Returns:
        The blurred images, same shape and dtype.

    Examples:
        >>> flat = torch.full((3, 8, 8), 0.25)
        >>> torch.allclose(gaussian_blur(flat, sigma=2.0), flat)
        True
    """
    if not image.is_floating_point():
        raise TypeError(f"image must be a float tensor, got {image.dtype}.")
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0, got {sigma}.")
    radius = max(1, int(4 * sigma + 0.5))
    offsets = torch.arange(-radius, radius + 1, dtype=image.dtype, device=image.device)
    # (2r + 1,)
    kernel = torch.exp(-(offsets**2) / (2 * sigma**2))
    kernel = kernel / kernel.sum()
    shape = image.shape
    # (N, 1, H, W)
    flat = image.reshape(-1, 1, *shape[-2:])
    flat = F.pad(flat, (radius, radius, radius, radius), mode="replicate")
    flat = F.conv2d(flat, kernel.view(1, 1, 1, -1))
    flat = F.conv2d(flat, kernel.view(1, 1, -1, 1))
    return flat.reshape(shape)


def occlusion_saliency(
    policy: Callable[[torch.Tensor], torch.Tensor],
    frame: torch.Tensor,
    *,
    stride: int = 5,
    sigma: float = 5.0,
    blur_sigma: float = 3.0,
    chunk_size: int | None = None,
) -> torch.Tensor:
    """Greydanus et al.'s occlusion saliency ``S(i, j) = 0.5 ||pi(I) - pi(I'_ij)||^2`` on a grid.

    All ``M`` perturbed frames go through ``policy`` in one batch (or in chunks
    of ``chunk_size`` frames), never one call per position.

    Args:
        policy (callable): Maps float frames ``(N, C, H, W)`` in ``[0, 1]`` to a
            deterministic output ``(N, ...)`` (e.g. the action mode ``(N, A)``).
        frame (Tensor): ``(C, H, W)``, uint8 in ``[0, 255]`` or float in ``[0, 1]``.
        stride (int, optional): Grid step. Defaults to ``5``.
        sigma (float, optional): Mask standard deviation. Defaults to ``5.0``.
        blur_sigma (float, optional): Blur of the occluding copy. Defaults to ``3.0``.
        chunk_size (int, optional): Frames per policy call; ``None`` sends all
            ``M`` at once. Defaults to ``None``.

    Returns:
        ``(Gh, Gw)`` scores in the frame's float dtype (float32 for uint8 frames),
        ``Gh = ceil(H / stride)``, ``Gw = ceil(W / stride)``;
        entry ``[a, b]`` belongs to the centre ``(a * stride, b * stride)``.

    Examples:
        >>> frame = torch.zeros(1, 10, 10)
        >>> frame[0, 5, 5] = 1.0
        >>> saliency = occlusion_saliency(lambda x: x[:, 0, 5, 5, None], frame, stride=5, sigma=2.0)
        >>> saliency.shape, saliency.argmax().item()  # the centre (5, 5) is grid entry [1, 1]
        (torch.Size([2, 2]), 3)
    """
    if frame.dim() != 3:
        raise ValueError(f"frame must have shape (C, H, W), got {tuple(frame.shape)}.")
    if chunk_size is not None and chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1 or None, got {chunk_size}.")
    # (C, H, W) in [0, 1]
    frame = frame if frame.is_floating_point() else frame.float() / 255.0
    _, height, width = frame.shape
    centres = occlusion_centres(height, width, stride).to(frame)
    # (M, 1, H, W)
    masks = gaussian_masks(centres, height, width, sigma)[:, None]
    # (C, H, W)
    blurred = gaussian_blur(frame, blur_sigma)
    # (M, C, H, W)
    perturbed = frame * (1 - masks) + blurred * masks
    with torch.no_grad():
        # (1, ...)
        reference = policy(frame[None]).to(frame.dtype)
        chunks = [perturbed] if chunk_size is None else perturbed.split(chunk_size)
        # (M, ...)
        outputs = torch.cat([policy(chunk).to(frame.dtype) for chunk in chunks])
    if outputs.shape[0] != perturbed.shape[0] or outputs.shape[1:] != reference.shape[1:]:
        raise ValueError(
            f"policy must map (N, C, H, W) frames to (N, ...) outputs; got {tuple(outputs.shape)} "
            f"for N={perturbed.shape[0]} and {tuple(reference.shape)} for N=1."
        )
    # (M,)
    scores = 0.5 * (outputs - reference).flatten(1).pow(2).sum(1)
    return scores.reshape(math.ceil(height / stride), math.ceil(width / stride))


def upsample_saliency(saliency: torch.Tensor, height: int, width: int, stride: int = 5) -> torch.Tensor:
    """Bilinearly interpolate a ``(Gh, Gw)`` grid map onto the ``(H, W)`` frame.

    Grid entry ``[a, b]`` sits on pixel ``(a * stride, b * stride)``; pixels past
    the last grid row or column take its value (no extrapolation).

    Args:
        saliency (Tensor): ``(Gh, Gw)`` from :func:`occlusion_saliency`.
        height (int): ``H``.
        width (int): ``W``.
        stride (int, optional): The grid's step. Defaults to ``5``.

    Returns:
        ``(H, W)`` float tensor equal to ``saliency`` on the grid pixels.

    Examples:
        >>> upsample_saliency(torch.tensor([[0.0, 2.0]]), 1, 4, stride=2).tolist()
        [[0.0, 1.0, 2.0, 2.0]]
    """
    if saliency.dim() != 2:
        raise ValueError(f"saliency must have shape (Gh, Gw), got {tuple(saliency.shape)}.")
    # (H, Gh) @ (Gh, Gw) @ (Gw, W)
    return (
        _interpolation_matrix(height, saliency.shape[0], stride, saliency)
        @ saliency.float()
        @ (_interpolation_matrix(width, saliency.shape[1], stride, saliency).T)
    )


def _interpolation_matrix(pixels: int, points: int, stride: int, like: torch.Tensor) -> torch.Tensor:
    """``(pixels, points)`` linear-interpolation weights from grid points ``0, stride, ...``."""
    # (pixels,) position of each pixel in grid units, held at the last point
    position = (torch.arange(pixels, dtype=torch.float32, device=like.device) / stride).clamp(max=points - 1)
    low = position.floor().long()
    high = (low + 1).clamp(max=points - 1)
    weight = position - low
    matrix = torch.zeros(pixels, points, device=like.device)
    rows = torch.arange(pixels, device=like.device)
    matrix.index_put_((rows, low), 1 - weight, accumulate=True)
    matrix.index_put_((rows, high), weight, accumulate=True)
    return matrix


def overlay(frame: np.ndarray, saliency: np.ndarray, *, scale: int = 4, alpha: float = 0.7) -> np.ndarray:
    """Blend a ``(H, W)`` map (normalised by its maximum) over a ``(H, W, 3)`` uint8 frame.

    Both are enlarged ``scale`` times (frame: nearest pixels, map: bilinear), and
    each pixel is mixed with the ``inferno`` colour of its score with weight
    ``alpha * score / max``.

    Args:
        frame (ndarray): ``(H, W, 3)`` uint8.
        saliency (ndarray): ``(H, W)`` non-negative scores (e.g. from
            :func:`upsample_saliency`).
        scale (int, optional): Enlargement. Defaults to ``4``.
        alpha (float, optional): Opacity of the map at its maximum. Defaults to ``0.7``.

    Returns:
        ``(scale * H, scale * W, 3)`` uint8 image; a map of zeros leaves the frame as is.

    Examples:
        >>> frame = np.full((2, 2, 3), 100, dtype=np.uint8)
        >>> image = overlay(frame, np.array([[0.0, 0.0], [0.0, 1.0]]), scale=2)
        >>> image.shape, image[0, 0].tolist(), image[3, 3].tolist() != [100, 100, 100]
        ((4, 4, 3), [100, 100, 100], True)
    """
    from matplotlib import colormaps

    height, width = saliency.shape
    large = upsample_saliency(torch.as_tensor(saliency), height * scale, width * scale, scale).numpy()
    peak = large.max()
    weight = (alpha * large / peak if peak > 0 else np.zeros_like(large))[..., None]
    image = np.repeat(np.repeat(frame.astype(np.float32) / 255.0, scale, 0), scale, 1)
    colour = colormaps["inferno"](large / peak if peak > 0 else large)[..., :3]
    return (255 * ((1 - weight) * image + weight * colour)).round().astype(np.uint8)


def _parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_r2.analysis.saliency",
        description="Occlusion saliency of trained policies on the first frame of an episode.",
    )
    parser.add_argument("runs", nargs="+", help="run directories or checkpoint directories (one column each)")
    parser.add_argument("--task", default=None, help="DMC task to reset (default: each run's own task)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="env seeds (one row each)")
    parser.add_argument("--out", default="saliency.png", help="output PNG")
    parser.add_argument("--stride", type=int, default=5)
    parser.add_argument("--sigma", type=float, default=5.0, help="mask standard deviation (pixels)")
    parser.add_argument("--blur-sigma", type=float, default=3.0, help="blur of the occluding copy")
    parser.add_argument("--latent", choices=LATENTS, default="probs")
    parser.add_argument("--scale", type=int, default=4, help="display enlargement of the 64x64 frame")
    parser.add_argument("--device", default="cpu")
    return parser.parse_args(argv)


def _first_frame(task: str, seed: int, image_size: int, action_repeat: int, time_limit: int) -> torch.Tensor:
    """The ``(3, H, W)`` uint8 frame that ``make_env(task, seed=seed)`` shows at reset."""
    from torchrl_r2.envs import make_env

    env = make_env(task, image_size=image_size, action_repeat=action_repeat, seed=seed, time_limit=time_limit)
    with contextlib.closing(env):
        return env.reset().get("pixels")


def main(argv: list[str] | None = None) -> dict:
    """Command line: write the saliency grid PNG; return ``{(run, seed): (Gh, Gw) map}``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from torchrl_r2.analysis.runs import load_agent

    args = _parse_args(argv)
    maps, images, titles = {}, {}, {}
    for run in args.runs:
        agent, model, train = load_agent(run, device=args.device)
        policy = FirstStepPolicy(agent.nets, latent=args.latent).eval()
        task = args.task or train.env.task
        for seed in args.seeds:
            frame = _first_frame(task, seed, train.env.image_size, train.env.action_repeat, train.env.time_limit)
            saliency = occlusion_saliency(
                policy,
                frame.to(args.device),
                stride=args.stride,
                sigma=args.sigma,
                blur_sigma=args.blur_sigma,
            ).cpu()
            height, width = frame.shape[-2:]
            full = upsample_saliency(saliency, height, width, args.stride).numpy()
            maps[(run, seed)] = saliency
            images[(run, seed)] = overlay(frame.permute(1, 2, 0).numpy(), full, scale=args.scale)
            titles[(run, seed)] = f"{model.method.name} - {task} seed {seed}\nmax S = {saliency.max():.3g}"
            log.info("%s seed %d: max saliency %.4g", run, seed, float(saliency.max()))
    rows, columns = len(args.seeds), len(args.runs)
    fig, axes = plt.subplots(rows, columns, figsize=(3.2 * columns, 3.5 * rows), squeeze=False)
    for column, run in enumerate(args.runs):
        for row, seed in enumerate(args.seeds):
            ax = axes[row][column]
            ax.imshow(images[(run, seed)])
            ax.set_title(titles[(run, seed)], fontsize=8)
            ax.axis("off")
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    plt.close(fig)
    return maps


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    main()
