"""Grasp types shared by policies, selection and execution (frozen dataclasses).

Image quantities use pixel-index coordinates of the *full* camera image (integer = pixel centre, u = column,
v = row); angles are radians in ``[-pi/2, pi/2)`` with the convention of :mod:`grasp_sim.geometry`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from grasp_sim.errors import InvalidMapsError  # noqa: F401  (re-exported: policy output that cannot be used)


@dataclass(frozen=True)
class CropTransform:
    """Where a network's input came from in the full image.

    A square crop of ``size`` full-image pixels whose top-left pixel is ``(u0, v0)`` was resized to ``out_size``
    pixels. Map pixel ``(c, r)`` is full-image pixel ``u = u0 + (c + 0.5) * size / out_size - 0.5`` (same for v).
    """

    u0: int = 0
    v0: int = 0
    size: int = 0  # crop side in full-image pixels
    out_size: int = 0  # side of the map the network saw / returned

    @property
    def scale(self) -> float:
        """Full-image pixels per map pixel."""
        return self.size / self.out_size if self.out_size else 1.0

    def to_full(self, c: float, r: float) -> tuple[float, float]:
        """Map pixel (column c, row r) to full-image pixel-index (u, v)."""
        s = self.scale
        return self.u0 + (c + 0.5) * s - 0.5, self.v0 + (r + 0.5) * s - 0.5

    def to_map(self, u: float, v: float) -> tuple[float, float]:
        """Inverse of :meth:`to_full`."""
        s = self.scale
        return (u + 0.5 - self.u0) / s - 0.5, (v + 0.5 - self.v0) / s - 0.5

    @staticmethod
    def identity(width: int, height: int) -> CropTransform:
        """The transform of maps covering a full square image (``width == height``) or a non-square one 1:1."""
        return CropTransform(0, 0, max(width, height), max(width, height))


@dataclass(frozen=True)
class GraspMaps:
    """What a policy returns: per-pixel grasp maps of shape (h, w), float32.

    quality: grasp quality in [0, 1]. angle: closing direction, radians in [-pi/2, pi/2).
    width: jaw opening in *map* pixels (multiply by ``crop.scale`` for full-image pixels).
    crop: how map pixels map back to the full camera image.
    """

    quality: NDArray[np.float32]
    angle: NDArray[np.float32]
    width: NDArray[np.float32]
    crop: CropTransform = field(default_factory=CropTransform)

    def __post_init__(self) -> None:
        shapes = {}
        for name in ("quality", "angle", "width"):
            try:
                shapes[name] = np.shape(getattr(self, name))
            except ValueError as e:  # a ragged nested list
                raise InvalidMapsError(f"GraspMaps: the {name} map is not an array: {e}") from None
        if len(set(shapes.values())) != 1 or len(shapes["quality"]) != 2:
            raise InvalidMapsError(
                f"GraspMaps: quality, angle and width must be 2-D maps of one shape, got {shapes}"
            )


@dataclass(frozen=True)
class ImageGrasp:
    """A grasp in the full camera image.

    u, v: pixel-index coordinates of the grasp centre. theta: closing direction (rad, [-pi/2, pi/2)).
    width_px: jaw opening in full-image pixels. quality: the map value at the peak.
    """

    u: float
    v: float
    theta: float
    width_px: float
    quality: float


@dataclass(frozen=True)
class WorldGrasp:
    """A top-down grasp in the world frame.

    position: TCP position (3,), metres, the point midway between the pads at pad-centre depth.
    yaw: world angle of the jaw-closing direction about +z, radians in [-pi/2, pi/2).
    width: jaw opening to approach with, metres. quality: the policy's score.
    target_id: index of the object in the scene (-1 when the grasp is not on an object).
    """

    position: tuple[float, float, float]
    yaw: float
    width: float
    quality: float = 1.0
    target_id: int = -1

    def as_array(self) -> NDArray[np.float64]:
        return np.asarray(self.position, dtype=float)
