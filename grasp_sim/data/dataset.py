"""Augmentation and a torch Dataset that turns :class:`GraspSample` objects into network inputs and targets.

One similarity transform per sample — crop window, zoom, rotation — is applied to RGB, depth, mask and
rectangles alike, as GG-CNN and GR-ConvNet train (a crop about the grasps' centre, zoom drawn from [0.5, 1],
rotation by one of 0, π/2, π, 3π/2). The window is resampled straight to ``spec.input_size`` with one
``cv2.warpAffine``, which works in pixel-index coordinates (integer = pixel centre), the coordinates of the
rectangles (DESIGN.md). A window of ``side`` source pixels centred on ``centre`` and rotated by α maps source
point p to

    p' = k · R(α) · (p − centre) + ((s − 1)/2, (s − 1)/2),   k = s / side,

with s = ``spec.input_size`` and R(α) rotating the picture counter-clockwise as displayed; without rotation this
is DESIGN.md's crop formula u = u0 + (c + 0.5)·side/s − 0.5. A rectangle's centre maps the same way, θ → θ + α
(wrapped to [−π/2, π/2)), width and length scale by k.

Inputs are then built by :func:`grasp_sim.networks.base.preprocess` itself on the s × s images (invalid depth
filled by ``spec.depth_fill``, depth → ``clip(d − mean, −1, 1)``, RGB → ``rgb/255 − mean``, channels in
``spec.channels`` order), so training sees exactly what inference feeds. Depth is resampled as a normalised
average of its valid pixels (a pixel stays NaN when fewer than half of its interpolation weight is valid), so
holes do not bleed into their neighbours. Pixels the window takes from outside the image are reflected
(``BORDER_REFLECT_101``, like GG-CNN's ``symmetric`` rotation).

Targets come from :mod:`grasp_sim.networks.labels`: ``encoding="binary"`` (GG-CNN) or ``"gaussian"`` (σ in
output pixels), width targets divided by ``spec.width_scale``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray
from torch.utils.data import Dataset

from grasp_sim.data.formats import DatasetWarning, GraspSample, SampleError
from grasp_sim.networks.base import NetworkSpec, preprocess
from grasp_sim.networks.labels import GraspTargets, encode_binary, encode_gaussian

ENCODINGS = ("binary", "gaussian")
#: The rotations GG-CNN and GR-ConvNet draw from (radians).
QUARTER_TURNS = (0.0, math.pi / 2, math.pi, 3 * math.pi / 2)


@dataclass(frozen=True)
class Augmentation:
    """Random crop, zoom and rotation, drawn per sample from a numpy Generator.

    crop_size: side of the square window at zoom 1, source pixels (None: the image's shorter side; GG-CNN uses
        300 on Cornell, GR-ConvNet 224 at its input size).
    zoom: (low, high) range of the window fraction (window side = crop_size · zoom; 0.5 = twice magnified);
        the papers draw from (0.5, 1.0).
    rotations: angles (radians) one of which is drawn uniformly; () for none.
    max_rotation: a further uniform rotation in [−max_rotation, max_rotation] (radians), 0 for none.
    max_shift: uniform jitter of the window centre in each of u, v (source pixels).
    centre: ``"grasps"`` (the mean centre of the positive rectangles, as the papers crop) or ``"image"``.
    """

    crop_size: int | None = None
    zoom: tuple[float, float] = (0.5, 1.0)
    rotations: tuple[float, ...] = QUARTER_TURNS
    max_rotation: float = 0.0
    max_shift: float = 0.0
    centre: str = "grasps"

    def __post_init__(self) -> None:
        lo, hi = self.zoom
        if not 0 < lo <= hi:
            raise ValueError(f"zoom range must satisfy 0 < low <= high, got {self.zoom}")
        if self.crop_size is not None and self.crop_size <= 0:
            raise ValueError(f"crop_size must be positive, got {self.crop_size}")
        if self.max_rotation < 0 or self.max_shift < 0:
            raise ValueError("max_rotation and max_shift must be >= 0")
        if self.centre not in ("grasps", "image"):
            raise ValueError(f"centre {self.centre!r} not in ('grasps', 'image')")


#: No randomness: a centred crop of the shorter side about the grasps' centre (evaluation).
NO_AUGMENTATION = Augmentation(zoom=(1.0, 1.0), rotations=())


@dataclass(frozen=True)
class AugmentTransform:
    """A square window of ``side`` source pixels about ``centre`` (u, v), rotated by ``angle`` (radians,
    counter-clockwise as displayed), resampled to ``out_size`` × ``out_size`` pixels."""

    centre: tuple[float, float]
    side: float
    angle: float
    out_size: int

    @property
    def scale(self) -> float:
        """Output pixels per source pixel."""
        return self.out_size / self.side

    @property
    def matrix(self) -> NDArray[np.float64]:
        """The 2 × 3 affine map of source pixel-index (u, v) to output pixel-index coordinates."""
        k, c, s = self.scale, math.cos(self.angle), math.sin(self.angle)
        a = k * np.array([[c, s], [-s, c]])
        mid = (self.out_size - 1) / 2.0
        t = np.array([mid, mid]) - a @ np.asarray(self.centre, dtype=float)
        return np.column_stack([a, t])

    def apply_points(self, points: ArrayLike) -> NDArray[np.float64]:
        """Source points (N, 2) (u, v) → output pixel-index coordinates (N, 2)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        m = self.matrix
        return p @ m[:, :2].T + m[:, 2]

    def apply_grasps(self, grasps: ArrayLike) -> NDArray[np.float64]:
        """Rectangles (N, 5) in source pixels → output pixels: centre mapped, θ + angle, sizes × scale."""
        g = np.asarray(grasps, dtype=float).reshape(-1, 5)
        out = g.copy()
        out[:, :2] = self.apply_points(g[:, :2])
        out[:, 2] = (g[:, 2] + self.angle + math.pi / 2) % math.pi - math.pi / 2
        out[:, 3:5] = g[:, 3:5] * self.scale
        return out

    def _warp(self, img: NDArray[Any], interp: int) -> NDArray[Any]:
        s = self.out_size
        return cv2.warpAffine(img, self.matrix, (s, s), flags=interp, borderMode=cv2.BORDER_REFLECT_101)

    def warp_rgb(self, rgb: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """(H, W, 3) uint8 → (s, s, 3) uint8, area-averaged when shrinking by more than 2, else bilinear."""
        img = np.ascontiguousarray(rgb)
        if self.scale < 0.5:  # pre-shrink so bilinear sampling does not alias
            img, t = self._prescale(img)
            return t._warp(img, cv2.INTER_LINEAR)
        return self._warp(img, cv2.INTER_LINEAR)

    def warp_depth(self, depth: NDArray[np.float32]) -> NDArray[np.float32]:
        """(H, W) metres, NaN invalid → (s, s) float32, NaN where under half the sampled weight was valid."""
        d = np.asarray(depth, dtype=np.float32)
        valid = np.isfinite(d) & (d > 0)
        stack = np.dstack([np.where(valid, d, 0.0), valid]).astype(np.float32)
        t = self
        if self.scale < 0.5:
            stack, t = self._prescale(stack)
        w = t._warp(stack, cv2.INTER_LINEAR)
        out = np.full(w.shape[:2], np.nan, np.float32)
        ok = w[..., 1] >= 0.5
        out[ok] = w[..., 0][ok] / w[..., 1][ok]
        return out

    def warp_mask(self, mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """(H, W) bool → (s, s) bool, nearest neighbour."""
        return self._warp(np.asarray(mask, np.uint8), cv2.INTER_NEAREST) > 0

    def _prescale(self, img: NDArray[Any]) -> tuple[NDArray[Any], AugmentTransform]:
        """Shrink the image by an integer factor f (INTER_AREA) and return the equivalent transform on it."""
        f = max(1, int(math.floor(0.5 / self.scale)))
        h, w = img.shape[:2]
        small = cv2.resize(img, (max(1, w // f), max(1, h // f)), interpolation=cv2.INTER_AREA)
        sy, sx = h / small.shape[0], w / small.shape[1]
        # pixel-index coordinates under a resize by (sx, sy): u_small = (u + 0.5) / sx − 0.5
        cu = (self.centre[0] + 0.5) / sx - 0.5
        cv = (self.centre[1] + 0.5) / sy - 0.5
        if small.ndim == 3 and img.ndim == 3 and small.shape[2] != img.shape[2]:
            small = small.reshape(*small.shape[:2], img.shape[2])
        return small, AugmentTransform((cu, cv), self.side / ((sx + sy) / 2), self.angle, self.out_size)


def draw_transform(
    shape: tuple[int, int],
    grasps: ArrayLike,
    out_size: int,
    aug: Augmentation,
    rng: np.random.Generator,
) -> AugmentTransform:
    """Draw one :class:`AugmentTransform` for an image of ``shape`` (H, W) with positive rectangles (N, 5)."""
    h, w = int(shape[0]), int(shape[1])
    g = np.asarray(grasps, dtype=float).reshape(-1, 5)
    if aug.centre == "grasps" and len(g):
        cu, cv = float(g[:, 0].mean()), float(g[:, 1].mean())
    else:
        cu, cv = (w - 1) / 2.0, (h - 1) / 2.0
    crop = float(aug.crop_size if aug.crop_size is not None else min(h, w))
    lo, hi = aug.zoom
    zoom = float(rng.uniform(lo, hi)) if hi > lo else lo
    side = crop * zoom
    # keep the unzoomed crop inside the image where it fits, as the papers clip it to the image bounds
    half = crop / 2.0
    if crop <= w:
        cu = min(max(cu, half - 0.5), w - 0.5 - half)
    if crop <= h:
        cv = min(max(cv, half - 0.5), h - 0.5 - half)
    if aug.max_shift > 0:
        cu += float(rng.uniform(-aug.max_shift, aug.max_shift))
        cv += float(rng.uniform(-aug.max_shift, aug.max_shift))
    angle = float(aug.rotations[rng.integers(len(aug.rotations))]) if aug.rotations else 0.0
    if aug.max_rotation > 0:
        angle += float(rng.uniform(-aug.max_rotation, aug.max_rotation))
    return AugmentTransform((cu, cv), side, angle, int(out_size))


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class AugmentedSample:
    """A sample after its :class:`AugmentTransform`: rgb (s, s, 3) uint8, depth (s, s) float32 (NaN invalid),
    grasps (N, 5) in output pixels, mask (s, s) bool or None."""

    rgb: NDArray[np.uint8]
    depth: NDArray[np.float32]
    grasps: NDArray[np.float64]
    mask: NDArray[np.bool_] | None
    transform: AugmentTransform


def augment(
    sample: GraspSample, out_size: int, aug: Augmentation, rng: np.random.Generator
) -> AugmentedSample:
    """Draw a transform for ``sample`` and apply it to its images and positive rectangles."""
    t = draw_transform(sample.shape, sample.grasps, out_size, aug, rng)
    return apply_transform(sample, t)


def apply_transform(sample: GraspSample, t: AugmentTransform) -> AugmentedSample:
    """Apply one transform to a sample's RGB, depth, mask and positive rectangles."""
    mask = t.warp_mask(sample.mask) if sample.mask is not None else None
    return AugmentedSample(t.warp_rgb(sample.rgb), t.warp_depth(sample.depth), t.apply_grasps(sample.grasps), mask, t)


def encode_targets(
    grasps: ArrayLike, size: int, spec: NetworkSpec, *, encoding: str = "binary", sigma: float = 32.0
) -> GraspTargets:
    """Targets on a ``size`` × ``size`` map for rectangles in map pixels (binary or Gaussian encoder)."""
    if encoding == "binary":
        return encode_binary(grasps, (size, size), spec.width_scale)
    if encoding == "gaussian":
        return encode_gaussian(grasps, (size, size), spec.width_scale, sigma=sigma)
    raise ValueError(f"encoding {encoding!r} not in {ENCODINGS}")


class GraspDataset(Dataset):
    """Training pairs for a network: ``dataset[i] → (input C×S×S, (quality, cos2θ, sin2θ, width) each 1×S×S, i)``.

    samples: a sequence of :class:`GraspSample` (a list, or a reader such as
        :class:`~grasp_sim.data.formats.CornellSource` that loads lazily).
    spec: the network's :class:`NetworkSpec` (input size, modality, width scale, depth fill).
    encoding: ``"binary"`` or ``"gaussian"`` (σ = ``sigma`` output pixels).
    augmentation: an :class:`Augmentation`, or None for :data:`NO_AUGMENTATION` (evaluation).
    seed: augmentation draws use ``numpy.random.default_rng([seed, epoch, i])``, so item ``i`` is the same in
        every worker process and run, and changes with :meth:`set_epoch`.
    A sample whose file cannot be read is replaced by the next readable one with a
    :class:`~grasp_sim.data.formats.DatasetWarning` (the returned index says which), unless ``strict``.
    """

    def __init__(
        self,
        samples: Sequence[GraspSample],
        spec: NetworkSpec,
        *,
        encoding: str = "binary",
        augmentation: Augmentation | None = None,
        sigma: float = 32.0,
        seed: int = 0,
        strict: bool = False,
    ):
        if encoding not in ENCODINGS:
            raise ValueError(f"encoding {encoding!r} not in {ENCODINGS}")
        if len(samples) == 0:
            raise ValueError("GraspDataset needs at least one sample")
        self.samples = samples
        self.spec = spec
        self.encoding = encoding
        self.augmentation = augmentation if augmentation is not None else NO_AUGMENTATION
        self.sigma = float(sigma)
        self.seed = int(seed)
        self.strict = strict
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Draw different augmentations from now on (call at the start of each epoch)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.samples)

    def _sample(self, index: int) -> tuple[GraspSample, int]:
        n = len(self.samples)
        for k in range(n):
            j = (index + k) % n
            try:
                return self.samples[j], j
            except SampleError as err:
                if self.strict:
                    raise
                warnings.warn(f"{err}; using the next sample", DatasetWarning, stacklevel=3)
        raise SampleError(getattr(self.samples, "root", "."), "no sample of the dataset could be read")

    def __getitem__(self, index: int) -> tuple[torch.Tensor, tuple[torch.Tensor, ...], int]:
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} samples")
        sample, used = self._sample(int(index))
        rng = np.random.default_rng([self.seed, self.epoch, used])
        s = self.spec.input_size
        a = augment(sample, s, self.augmentation, rng)
        needs_depth = self.spec.modality in ("depth", "rgbd")
        needs_rgb = self.spec.modality in ("rgb", "rgbd")
        x = preprocess(a.depth if needs_depth else None, a.rgb if needs_rgb else None, self.spec)[0]
        targets = encode_targets(a.grasps, s, self.spec, encoding=self.encoding, sigma=self.sigma)
        maps = tuple(torch.from_numpy(np.ascontiguousarray(m))[None] for m in targets.maps())
        return x, maps, used
