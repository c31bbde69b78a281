"""Label encoders: grasp rectangles → training targets (quality, cos 2θ, sin 2θ, width maps).

A grasp rectangle is given by its parameters ``(u, v, theta, width, length)`` in map pixels:

* ``(u, v)``: centre, pixel-index coordinates (integer = pixel centre; u = column, v = row);
* ``theta``: jaw-closing direction, radians, the direction ``(cos θ, −sin θ)`` in ``(u, v)`` (DESIGN.md);
* ``width``: jaw opening, pixels (the rectangle's side along the closing direction);
* ``length``: finger size, pixels (the side across it).

:func:`params_from_corners` converts Cornell-style four-corner rectangles, whose first edge (corner 0 → 1)
is the closing direction.

Two encodings:

* :func:`encode_binary` — GG-CNN's: quality 1 inside the rectangle shrunk to the central third of its opening
  (``fraction`` = 1/3 of ``width``; the finger side is kept, as GG-CNN draws it), 0 elsewhere; angle and width
  written over the same pixels, later rectangles over earlier ones;
* :func:`encode_gaussian` — the Gaussian grasp representation of Efficient Grasp and Improved-GCNN: inside the
  same region, quality ``exp(−Δu²/2σu² − Δv²/2σv²)`` about the rectangle centre; overlaps keep the larger
  value. σ = T in map pixels; T = 32 was best in both papers. The learnable-scale variant σ = σ0·exp(Δs)
  (σ0 = 32, Δs learned) is :class:`LearnableGaussianScale`, fed by :func:`gaussian_geometry`.

Width targets are ``clip(width / width_scale, 0, 1)`` with the network's :attr:`NetworkSpec.width_scale`, the
same number :func:`grasp_sim.networks.base.postprocess` multiplies by.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray
from torch import nn


def _pair(sigma: float | tuple[float, float]) -> tuple[float, float]:
    if isinstance(sigma, tuple | list):
        su, sv = sigma
        return float(su), float(sv)
    return float(sigma), float(sigma)


def as_grasps(grasps: ArrayLike) -> NDArray[np.float64]:
    """``grasps`` as an (N, 5) float array of (u, v, theta, width, length) rows (empty → (0, 5)); ValueError else."""
    g = np.asarray(grasps, dtype=float)
    if g.size == 0:
        return np.zeros((0, 5))
    g = np.atleast_2d(g)
    if g.ndim != 2 or g.shape[1] != 5:
        raise ValueError(f"grasps must be (N, 5) rows of (u, v, theta, width, length), got shape {g.shape}")
    return g


def rectangle_corners(u: float, v: float, theta: float, width: float, length: float) -> NDArray[np.float64]:
    """The four corners (4, 2) as (u, v); corner 0 → 1 runs along the closing direction (the width side)."""
    a = np.array([math.cos(theta), -math.sin(theta)])  # closing direction in (u, v)
    b = np.array([math.sin(theta), math.cos(theta)])  # across it
    c = np.array([u, v])
    hw, hl = width / 2.0, length / 2.0
    return np.stack([c - hw * a - hl * b, c + hw * a - hl * b, c + hw * a + hl * b, c - hw * a + hl * b])


def params_from_corners(corners: ArrayLike) -> NDArray[np.float64]:
    """(u, v, theta, width, length) of a rectangle given as four (u, v) corners (4, 2) or many (N, 4, 2).

    The edge from corner 0 to corner 1 is the closing direction (Cornell's convention, as GG-CNN reads it).
    θ is wrapped to [−π/2, π/2).
    """
    c = np.asarray(corners, dtype=float)
    single = c.ndim == 2
    c = c.reshape(-1, 4, 2)
    centre = c.mean(axis=1)
    e01 = c[:, 1] - c[:, 0]
    e12 = c[:, 2] - c[:, 1]
    theta = np.arctan2(-e01[:, 1], e01[:, 0])
    theta = (theta + math.pi / 2) % math.pi - math.pi / 2
    out = np.column_stack([centre[:, 0], centre[:, 1], theta, np.hypot(*e01.T), np.hypot(*e12.T)])
    return out[0] if single else out


@dataclass(frozen=True)
class GraspTargets:
    """Training targets, each (H, W) float32: quality, cos 2θ, sin 2θ, width / width_scale."""

    quality: NDArray[np.float32]
    cos2: NDArray[np.float32]
    sin2: NDArray[np.float32]
    width: NDArray[np.float32]

    def as_tensors(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Four 1 × 1 × H × W tensors in the network's output order."""
        return tuple(torch.from_numpy(np.ascontiguousarray(m))[None, None] for m in self.maps())  # type: ignore

    def maps(self) -> tuple[NDArray[np.float32], ...]:
        return self.quality, self.cos2, self.sin2, self.width


def stack_targets(
    targets: Sequence[GraspTargets],
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """A batch of targets as four N × 1 × H × W tensors."""
    return tuple(  # type: ignore[return-value]
        torch.from_numpy(np.stack([t.maps()[i] for t in targets]))[:, None] for i in range(4)
    )


def _region(g: NDArray[np.float64], shape: tuple[int, int], fraction: float):
    """Pixels of the rectangle's central region: (rows, cols, du, dv) for pixel centres inside it."""
    h, w = shape
    u, v, theta, width, length = g
    hw, hl = abs(width) * fraction / 2.0, abs(length) / 2.0
    reach = math.hypot(hw, hl)
    c0, c1 = max(0, math.floor(u - reach)), min(w - 1, math.ceil(u + reach))
    r0, r1 = max(0, math.floor(v - reach)), min(h - 1, math.ceil(v + reach))
    if c0 > c1 or r0 > r1:
        return None
    cols, rows = np.meshgrid(np.arange(c0, c1 + 1), np.arange(r0, r1 + 1))
    du, dv = cols - u, rows - v
    ct, st = math.cos(theta), math.sin(theta)
    s = du * ct - dv * st  # along the closing direction (cos θ, −sin θ)
    t = du * st + dv * ct  # across it
    inside = (np.abs(s) <= hw + 1e-9) & (np.abs(t) <= hl + 1e-9)
    if not inside.any():  # a rectangle thinner than a pixel still marks the pixel nearest its centre
        ui, vi = int(round(u)), int(round(v))
        if not (0 <= ui < w and 0 <= vi < h):
            return None
        inside = (cols == ui) & (rows == vi)
    return rows[inside], cols[inside], du[inside], dv[inside]


def _check(shape: tuple[int, int], width_scale: float, fraction: float) -> tuple[int, int]:
    if width_scale <= 0:
        raise ValueError(f"width_scale must be positive, got {width_scale}")
    if not 0 < fraction <= 1:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    h, w = (int(shape[0]), int(shape[1]))
    return h, w


def encode_binary(
    grasps: ArrayLike, shape: tuple[int, int], width_scale: float, *, fraction: float = 1.0 / 3.0
) -> GraspTargets:
    """GG-CNN's binary centre-third encoding of rectangles ``(N, 5)`` onto an (H, W) map.

    shape: (H, W) of the map. width_scale: the network's spec.width_scale. fraction: the part of the opening
    marked positive (1/3 in GG-CNN).
    """
    h, w = _check(shape, width_scale, fraction)
    q = np.zeros((h, w), np.float32)
    cos2 = np.zeros((h, w), np.float32)
    sin2 = np.zeros((h, w), np.float32)
    wid = np.zeros((h, w), np.float32)
    for g in as_grasps(grasps):
        reg = _region(g, (h, w), fraction)
        if reg is None:
            continue
        rows, cols, _, _ = reg
        q[rows, cols] = 1.0
        cos2[rows, cols] = math.cos(2 * g[2])
        sin2[rows, cols] = math.sin(2 * g[2])
        wid[rows, cols] = min(max(abs(g[3]) / width_scale, 0.0), 1.0)
    return GraspTargets(q, cos2, sin2, wid)


@dataclass(frozen=True)
class GaussianGeometry:
    """Per-pixel geometry for Gaussian quality targets, each (H, W) float32.

    du, dv: offset of the pixel from the centre of the rectangle that owns it (pixels); mask: 1 inside some
    rectangle's central region; cos2, sin2, width: that rectangle's angle and width targets.
    """

    du: NDArray[np.float32]
    dv: NDArray[np.float32]
    mask: NDArray[np.float32]
    cos2: NDArray[np.float32]
    sin2: NDArray[np.float32]
    width: NDArray[np.float32]

    def quality(self, sigma: float | tuple[float, float]) -> NDArray[np.float32]:
        su, sv = _pair(sigma)
        q = np.exp(-(self.du**2) / (2 * su**2) - (self.dv**2) / (2 * sv**2)) * self.mask
        return q.astype(np.float32)


def gaussian_geometry(
    grasps: ArrayLike,
    shape: tuple[int, int],
    width_scale: float,
    *,
    sigma: float | tuple[float, float] = 32.0,
    fraction: float = 1.0 / 3.0,
) -> GaussianGeometry:
    """Assign each pixel of the rectangles' central regions to the rectangle whose Gaussian (at ``sigma``) is
    largest there, and record its offsets and targets. ``sigma`` (pixels) only decides ownership."""
    h, w = _check(shape, width_scale, fraction)
    su, sv = _pair(sigma)
    best = np.full((h, w), -1.0)
    du = np.zeros((h, w), np.float32)
    dv = np.zeros((h, w), np.float32)
    cos2 = np.zeros((h, w), np.float32)
    sin2 = np.zeros((h, w), np.float32)
    wid = np.zeros((h, w), np.float32)
    for g in as_grasps(grasps):
        reg = _region(g, (h, w), fraction)
        if reg is None:
            continue
        rows, cols, pu, pv = reg
        val = np.exp(-(pu**2) / (2 * su**2) - (pv**2) / (2 * sv**2))
        win = val > best[rows, cols]
        rows, cols, pu, pv, val = rows[win], cols[win], pu[win], pv[win], val[win]
        best[rows, cols] = val
        du[rows, cols] = pu
        dv[rows, cols] = pv
        cos2[rows, cols] = math.cos(2 * g[2])
        sin2[rows, cols] = math.sin(2 * g[2])
        wid[rows, cols] = min(max(abs(g[3]) / width_scale, 0.0), 1.0)
    mask = (best >= 0).astype(np.float32)
    return GaussianGeometry(du, dv, mask, cos2, sin2, wid)


def encode_gaussian(
    grasps: ArrayLike,
    shape: tuple[int, int],
    width_scale: float,
    *,
    sigma: float | tuple[float, float] = 32.0,
    fraction: float = 1.0 / 3.0,
) -> GraspTargets:
    """Gaussian grasp representation with fixed scale ``sigma`` = T (pixels; T = 32 in the papers)."""
    geo = gaussian_geometry(grasps, shape, width_scale, sigma=sigma, fraction=fraction)
    return GraspTargets(geo.quality(sigma), geo.cos2, geo.sin2, geo.width)


class LearnableGaussianScale(nn.Module):
    """Gaussian quality targets with learnable scale σ = σ0 · exp(Δs), Δs = (Δs_u, Δs_v) initialised to 0.

    Train its parameter with the network (it is part of the loss): ``q = scale(du, dv, mask)`` with tensors
    from :func:`gaussian_geometry` (any matching shapes, e.g. N × 1 × H × W).
    """

    def __init__(self, sigma0: float | tuple[float, float] = 32.0):
        super().__init__()
        self.sigma0: torch.Tensor
        self.register_buffer("sigma0", torch.tensor(_pair(sigma0), dtype=torch.float32))
        self.delta = nn.Parameter(torch.zeros(2))

    @property
    def sigma(self) -> torch.Tensor:
        """(σ_u, σ_v) in pixels."""
        return self.sigma0 * torch.exp(self.delta)

    def forward(self, du: torch.Tensor, dv: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        su, sv = self.sigma[0], self.sigma[1]
        return mask * torch.exp(-(du**2) / (2 * su**2) - (dv**2) / (2 * sv**2))
