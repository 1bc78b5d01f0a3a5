"""LaProp with adaptive gradient clipping and a linear warm-up: the authors' optimiser.

Why it replaces :class:`torchrl.trainers.algorithms.DreamerV3Optimizer` as our
default (``R2DreamerConfig.optimizer="laprop"``; ``"torchrl"`` keeps TorchRL's):

- TorchRL's warm-up is ``lr * (k - 1) / W`` at update ``k = 1, 2, ...``, so its
  first update does not move the parameters; the authors' is ``lr * min(1, k / W)``
  (``LambdaLR`` of ``(step + 1) / W``), so the first update uses ``lr / W``.
- TorchRL keeps the momentum of ``g / denom`` and divides it by ``1 - beta1^t``;
  LaProp keeps the momentum of ``lr_t * g / denom`` and divides it by an EMA of the
  learning rate itself. Both agree while ``lr`` is constant and differ during the
  warm-up, where LaProp's correction stays exact.

The maths (the authors' ``optim/laprop.py`` and ``optim/agc.py``), per parameter tensor at update ``t``:

.. code-block:: text

    lr_t = lr * min(1, t / W)                          (W = 0: lr_t = lr)
    g   <- g / max(1, |g| / (agc * max(|p|, pmin)))   (AGC, L2 norms per tensor; agc = 0: off)
    v   <- beta2 * v + (1 - beta2) * g^2
    denom = sqrt(v / (1 - beta2^t)) + eps
    m   <- beta1 * m + (1 - beta1) * lr_t * g / denom
    L_t  = beta1 * L_{t-1} + (1 - beta1) * lr_t        (L_0 = 0, one per group)
    p   <- p - (lr_t / L_t) * m

The parameter gradients are read, never modified. Moments are kept in at least
float32, with Python-float scalars only (no host sync).

How the step runs (issue 15: one eager update launched about 1,100 optimiser
kernels, mostly per-tensor pieces of the ``torch._foreach_*`` calls): the
parameters of each group, device and dtype live in one flat buffer (the
constructor makes every such parameter a view of it, with the same values,
shapes and autograd behaviour) and so do their moments. A step gathers the
gradients with one ``torch.cat`` and runs AGC (per-tensor norms by one segment
sum each), the moments and the parameter update on the flat buffers, about
twenty kernels whatever the number of tensors. When a parameter or a moment no
longer aliases its buffer (``module.to``, ``load_state_dict(assign=True)``, this
optimiser's ``load_state_dict``) the buffer is rebuilt from the current values
before the step; a bucket where some parameter has no gradient, or a
non-contiguous or sparse one, takes the per-tensor ``torch._foreach_*`` path.
The two paths compute the same formulas (sums in a different order).

Saving: a ``state_dict`` of the whole model (or of this optimiser) stores each flat
buffer once. ``torch.save`` of one part alone, e.g. ``actor.state_dict()``, stores the
views' whole buffer; save ``{k: v.clone() for k, v in part.state_dict().items()}``
to keep such a file small.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import torch

from torchrl_r2.validation import check_number

__all__ = ["LaProp"]


class LaProp(torch.optim.Optimizer):
    """LaProp with per-tensor adaptive gradient clipping and a linear learning-rate warm-up.

    Same constructor keywords and parameter-group entries as TorchRL's
    ``DreamerV3Optimizer`` (``lr``, ``agc``, ``parameter_norm_min``, ``beta1``,
    ``beta2``, ``eps``, ``warmup_steps``, ``step``), plus the group's learning-rate
    EMA ``lr_average`` (``L_t``); see the module docstring for the update. Parameters
    without a gradient are skipped; a step where no parameter has one raises
    ``RuntimeError``, as TorchRL's does. ``state_dict`` / ``load_state_dict`` save and
    restore the moments, the step counts and ``lr_average``; loading a
    ``DreamerV3Optimizer`` state raises ``ValueError``.

    Args:
        params (iterable of Tensor or dict): Parameters or parameter groups (group
            entries override the keywords).

    Keyword Args:
        lr (float, optional): Learning rate after the warm-up. Defaults to ``4e-5``.
        agc (float, optional): Clip ratio of the gradient norm to the parameter
            norm; ``0`` disables clipping. Defaults to ``0.3``.
        parameter_norm_min (float, optional): Floor of the parameter norm in the
            clip. Defaults to ``1e-3``.
        beta1 (float, optional): Momentum decay. Defaults to ``0.9``.
        beta2 (float, optional): Decay of the squared-gradient average. Defaults to ``0.999``.
        eps (float, optional): Added to the RMS denominator. Defaults to ``1e-20``.
        warmup_steps (int, optional): Updates ``W`` of the linear warm-up; ``0``
            disables it. Defaults to ``1000``.

    Examples:
        >>> import torch
        >>> from torchrl_r2.optim import LaProp
        >>> parameter = torch.nn.Parameter(torch.tensor([1.0, -2.0]))
        >>> optimizer = LaProp([parameter], lr=0.1, warmup_steps=10)
        >>> parameter.sum().backward()
        >>> optimizer.step()  # the first update moves each entry by lr / W against its gradient
        >>> parameter.data
        tensor([ 0.9900, -2.0100])
    """

    def __init__(
        self,
        params: Iterable[torch.Tensor] | Iterable[dict[str, Any]],
        *,
        lr: float = 4e-5,
        agc: float = 0.3,
        parameter_norm_min: float = 1e-3,
        beta1: float = 0.9,
        beta2: float = 0.999,
        eps: float = 1e-20,
        warmup_steps: int = 1000,
    ):
        check_number("lr", lr, low=0, strict=True)
        check_number("agc", agc, low=0)
        check_number("parameter_norm_min", parameter_norm_min, low=0, strict=True)
        check_number("beta1", beta1, low=0, high=1)
        check_number("beta2", beta2, low=0, high=1)
        check_number("eps", eps, low=0)
        check_number("warmup_steps", warmup_steps, low=0, integer=True)
        defaults = {
            "lr": lr,
            "agc": agc,
            "parameter_norm_min": parameter_norm_min,
            "beta1": beta1,
            "beta2": beta2,
            "eps": eps,
            "warmup_steps": warmup_steps,
            "step": 0,
            "lr_average": 0.0,
        }
        super().__init__(params, defaults)
        # (group index, device, dtype) -> the flat storage of those parameters and their moments
        self._flat: dict[tuple[int, torch.device, torch.dtype], _FlatBucket] = {}
        for index, group in enumerate(self.param_groups):
            for key, parameters in _buckets(group["params"]).items():
                self._flat_bucket((index, *key), parameters)

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output; refuse another optimiser's state with a clear error.

        Raises:
            ValueError: a parameter group lacks ``lr_average`` (e.g. a checkpoint of
                TorchRL's ``DreamerV3Optimizer``, whose moments LaProp cannot use).
        """
        if any("lr_average" not in group for group in state_dict.get("param_groups", [])):
            raise ValueError(
                "LaProp.load_state_dict: this optimiser state was not saved by LaProp (its "
                "parameter groups have no 'lr_average'; TorchRL's DreamerV3Optimizer saves "
                "such states). Resume it with R2DreamerConfig(optimizer='torchrl')."
            )
        super().load_state_dict(state_dict)

    @torch.no_grad()
    def step(self, closure: Callable[[], torch.Tensor] | None = None) -> torch.Tensor | None:
        """Apply one update to every parameter with a gradient; return the closure's loss.

        Args:
            closure (callable, optional): Re-evaluates the model and returns the
                loss (run with gradients enabled). Defaults to ``None``.
        """
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        if not any(p.grad is not None for group in self.param_groups for p in group["params"]):
            raise RuntimeError("LaProp received no parameter gradients.")
        for index, group in enumerate(self.param_groups):
            group["step"] += 1
            step, beta1 = group["step"], group["beta1"]
            warmup = group["warmup_steps"]
            lr = group["lr"] * (min(1.0, step / warmup) if warmup else 1.0)
            group["lr_average"] = beta1 * group["lr_average"] + (1 - beta1) * lr
            for key, parameters in _buckets(group["params"]).items():
                with_grad = [p for p in parameters if p.grad is not None]
                if not with_grad:
                    continue
                bucket = self._flat_bucket((index, *key), parameters)
                if (
                    bucket is not None
                    and bucket.holds(parameters)
                    and len(with_grad) == len(parameters)
                    and not any(p.grad.is_sparse for p in parameters)
                ):
                    self._update_flat(bucket, group, lr, step)
                else:
                    self._update(with_grad, group, lr, step)
        return loss

    def _flat_bucket(self, key: tuple, parameters: list[torch.Tensor]) -> _FlatBucket | None:
        """The flat storage of ``parameters``, made on first use; ``None`` while one is lazy (not built)."""
        bucket = self._flat.get(key)
        if bucket is None and not any(isinstance(p, torch.nn.parameter.UninitializedParameter) for p in parameters):
            bucket = self._flat[key] = _FlatBucket(parameters)
        return bucket

    def _update_flat(self, bucket: _FlatBucket, group: dict, lr: float, step: int) -> None:
        """LaProp on one flat bucket where every parameter has a dense gradient (module docstring)."""
        parameters = bucket.parameters
        dtype = torch.promote_types(parameters[0].dtype, torch.float32)
        beta1, beta2 = group["beta1"], group["beta2"]
        weights = bucket.parameters_flat()
        exp_avg, exp_avg_sq = bucket.moments_flat([self.state[p] for p in parameters], dtype)
        # (N,) every gradient, in the buffer's order; a new tensor, so the gradients are not modified
        grads = torch.cat([p.grad.reshape(-1) for p in parameters]).to(dtype)
        if group["agc"]:
            # |g| / (agc * max(|p|, pmin)) per tensor, floored at 1: the divisor of each gradient
            limits = bucket.norms(weights.to(dtype)).clamp_min_(group["parameter_norm_min"]).mul_(group["agc"])
            ratios = bucket.norms(grads).div_(limits).clamp_min_(1.0)
            grads = grads / bucket.spread(ratios)
        exp_avg_sq.mul_(beta2).addcmul_(grads, grads, value=1 - beta2)
        denominators = (exp_avg_sq / (1 - beta2**step)).sqrt_().add_(group["eps"])
        exp_avg.mul_(beta1).addcdiv_(grads, denominators, value=(1 - beta1) * lr)
        update = exp_avg if dtype == weights.dtype else exp_avg.to(weights.dtype)
        weights.add_(update, alpha=-lr / group["lr_average"])

    def _update(self, parameters: list[torch.Tensor], group: dict, lr: float, step: int) -> None:
        """LaProp on one device/dtype bucket of a group (see the module docstring)."""
        dtype = torch.promote_types(parameters[0].dtype, torch.float32)
        beta1, beta2 = group["beta1"], group["beta2"]
        # ``.to`` returns the gradient itself when its dtype already fits; no op below writes to it.
        grads = [p.grad.to(dtype) for p in parameters]
        if group["agc"]:
            weights = [p.to(dtype) for p in parameters]
            # |g| / (agc * max(|p|, pmin)), floored at 1: the divisor of each gradient
            limits = list(torch._foreach_norm(weights))
            torch._foreach_clamp_min_(limits, group["parameter_norm_min"])
            torch._foreach_mul_(limits, group["agc"])
            ratios = list(torch._foreach_div(list(torch._foreach_norm(grads)), limits))
            torch._foreach_clamp_min_(ratios, 1.0)
            grads = torch._foreach_div(grads, ratios)
        momenta, squares = [], []
        for parameter in parameters:
            state = self.state[parameter]
            if not state:
                state["exp_avg"] = torch.zeros_like(parameter, dtype=dtype)
                state["exp_avg_sq"] = torch.zeros_like(parameter, dtype=dtype)
            momenta.append(state["exp_avg"])
            squares.append(state["exp_avg_sq"])
        torch._foreach_mul_(squares, beta2)
        torch._foreach_addcmul_(squares, grads, grads, value=1 - beta2)
        denominators = torch._foreach_div(squares, 1 - beta2**step)
        torch._foreach_sqrt_(denominators)
        torch._foreach_add_(denominators, group["eps"])
        torch._foreach_mul_(momenta, beta1)
        torch._foreach_add_(momenta, torch._foreach_div(grads, denominators), alpha=(1 - beta1) * lr)
        updates = momenta if dtype == parameters[0].dtype else [m.to(parameters[0].dtype) for m in momenta]
        torch._foreach_add_(parameters, updates, alpha=-lr / group["lr_average"])


def _buckets(parameters: Iterable[torch.Tensor]) -> dict[tuple[torch.device, torch.dtype], list[torch.Tensor]]:
    """The parameters by device and dtype, in order."""
    buckets: dict[tuple[torch.device, torch.dtype], list[torch.Tensor]] = {}
    for parameter in parameters:
        buckets.setdefault((parameter.device, parameter.dtype), []).append(parameter)
    return buckets


class _FlatBucket:
    """Parameters of one device and dtype kept as views of one flat buffer, with their moments.

    The views are checked (by address, no kernel) before each use and the buffers
    rebuilt from the current values when something replaced a tensor.
    """

    def __init__(self, parameters: list[torch.Tensor]):
        self.parameters = parameters
        self.numels = [p.numel() for p in parameters]
        device = parameters[0].device
        # (P,) the tensors' sizes, for the per-tensor norms; (N,) the index of each entry's tensor
        self.lengths = torch.tensor(self.numels, device=device)
        self.owner = torch.repeat_interleave(torch.arange(len(parameters), device=device), self.lengths)
        self._weights: torch.Tensor | None = None
        self._moments: tuple[torch.Tensor, torch.Tensor] | None = None
        self.parameters_flat()

    def holds(self, parameters: list[torch.Tensor]) -> bool:
        """Whether ``parameters`` are this bucket's, in its order."""
        return len(parameters) == len(self.parameters) and all(a is b for a, b in zip(parameters, self.parameters))

    @staticmethod
    def _aliases(tensors: list[torch.Tensor], flat: torch.Tensor, numels: list[int]) -> bool:
        address, step = flat.data_ptr(), flat.element_size()
        for tensor, numel in zip(tensors, numels):
            if tensor.data_ptr() != address or not tensor.is_contiguous():
                return False
            address += numel * step
        return True

    def _point(self, tensors: list[torch.Tensor], flat: torch.Tensor) -> list[torch.Tensor]:
        return [view.view_as(t) for view, t in zip(flat.split(self.numels), tensors)]

    @torch.no_grad()
    def parameters_flat(self) -> torch.Tensor:
        """The flat parameter buffer; the parameters made its views again if one was replaced."""
        weights = self._weights
        if weights is None or not self._aliases(self.parameters, weights, self.numels):
            weights = torch.cat([p.detach().reshape(-1) for p in self.parameters])
            for parameter, view in zip(self.parameters, self._point(self.parameters, weights)):
                parameter.data = view
            self._weights = weights
        return weights

    @torch.no_grad()
    def moments_flat(self, states: list[dict], dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
        """The flat ``exp_avg`` and ``exp_avg_sq``; each state's entries are views of them.

        Missing moments (a first step) start at zero; moments that are not views
        (a loaded state) are copied in.
        """
        moments = self._moments
        names = ("exp_avg", "exp_avg_sq")
        if (
            moments is not None
            and moments[0].dtype == dtype
            and all(
                all(name in state for state in states)
                and self._aliases([state[name] for state in states], flat, self.numels)
                for name, flat in zip(names, moments)
            )
        ):
            return moments
        moments = []
        for name in names:
            flat = torch.cat(
                [
                    state[name].to(dtype).reshape(-1) if name in state else p.new_zeros(p.numel(), dtype=dtype)
                    for state, p in zip(states, self.parameters)
                ]
            )
            for state, view in zip(states, self._point(self.parameters, flat)):
                state[name] = view
            moments.append(flat)
        self._moments = moments = tuple(moments)
        return moments

    def norms(self, flat: torch.Tensor) -> torch.Tensor:
        """``(P,)`` L2 norm of each tensor's entries of ``flat``."""
        return torch.segment_reduce(flat * flat, "sum", lengths=self.lengths, unsafe=True).sqrt_()

    def spread(self, per_tensor: torch.Tensor) -> torch.Tensor:
        """``(N,)``: each tensor's value of ``per_tensor`` ``(P,)`` at each of its entries."""
        return per_tensor.index_select(0, self.owner)
