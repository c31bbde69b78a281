"""Losses over the four grasp maps (quality, cos 2θ, sin 2θ, width).

``smooth_l1`` is what GR-ConvNet, RS-ConvNet, Efficient Grasp, Improved-GCNN and FAGD-Net train with
(β = 1: ½x² for |x| < 1, |x| − ½ otherwise); ``mse`` is LRCNN's. The total is the sum of the four per-map
means, as the papers write it (Σ over m ∈ {q, cos 2θ, sin 2θ, w}).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F

MAP_NAMES = ("quality", "cos2", "sin2", "width")
LOSS_KINDS = ("smooth_l1", "mse", "l1")


def _match(p: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    t = t.to(dtype=p.dtype, device=p.device)
    if t.shape != p.shape:
        if t.numel() != p.numel():
            raise ValueError(f"target shape {tuple(t.shape)} does not match prediction {tuple(p.shape)}")
        t = t.reshape(p.shape)
    return t


def grasp_loss(
    pred: Sequence[torch.Tensor], target: Sequence[torch.Tensor], kind: str = "smooth_l1", beta: float = 1.0
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Sum over the four maps of the mean per-pixel loss; returns ``(total, {map name: loss})``.

    pred, target: four tensors each (N × 1 × H × W, or N × H × W for targets).
    kind: ``"smooth_l1"`` (β = ``beta``; FAGD-Net's Eq. 12, which its text calls "L1 loss"), ``"mse"`` or ``"l1"``
    (plain L1: on sparse quality labels it pulls every pixel to the median, 0).
    """
    if len(pred) != 4 or len(target) != 4:
        raise ValueError(f"need 4 predicted and 4 target maps, got {len(pred)} and {len(target)}")
    if kind not in LOSS_KINDS:
        raise ValueError(f"loss kind {kind!r} not in {LOSS_KINDS}")
    parts: dict[str, torch.Tensor] = {}
    for name, p, t in zip(MAP_NAMES, pred, target, strict=True):
        t = _match(p, t)
        if kind == "smooth_l1":
            parts[name] = F.smooth_l1_loss(p, t, beta=beta)
        elif kind == "l1":
            parts[name] = F.l1_loss(p, t)
        else:
            parts[name] = F.mse_loss(p, t)
    total = parts["quality"] + parts["cos2"] + parts["sin2"] + parts["width"]
    return total, parts


def smooth_l1_grasp_loss(
    pred: Sequence[torch.Tensor], target: Sequence[torch.Tensor], beta: float = 1.0
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    return grasp_loss(pred, target, "smooth_l1", beta)


def mse_grasp_loss(
    pred: Sequence[torch.Tensor], target: Sequence[torch.Tensor]
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    return grasp_loss(pred, target, "mse")
