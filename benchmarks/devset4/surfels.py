"""The surfel buffer (oriented coloured points on every surface) and the material table."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# material ids
LEAF, WAX, DRY, STONE, TAPE = 0, 1, 2, 3, 4

MATERIALS: dict[int, tuple[float, float, float]] = {
    LEAF: (0.02, 22.0, 0.30),
    WAX: (0.035, 40.0, 0.22),
    DRY: (0.018, 8.0, 0.10),
    STONE: (0.025, 12.0, 0.0),
    TAPE: (0.035, 40.0, 0.0),
}
"""material id -> (specular reflectance, Blinn-Phong exponent, leaf transmittance)."""


def srgb(r: float, g: float, b: float) -> np.ndarray:
    """An sRGB colour given as 0-255 -> linear reflectance (3,), float32."""
    c = np.array([r, g, b], np.float64) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return lin.astype(np.float32)


def mix(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Blend colours ``a`` and ``b`` (3,) or (n, 3) with weights ``w`` (n,): (n, 3)."""
    w = np.asarray(w, np.float32)[..., None]
    return (a * (1.0 - w) + b * w).astype(np.float32)


@dataclass
class SurfelBuffer:
    """Accumulates surfels: positions (vehicle frame, m), unit normals, linear albedo (0-1)
    and material ids; ``arrays`` stacks them."""

    pos: list[np.ndarray] = field(default_factory=list)
    nrm: list[np.ndarray] = field(default_factory=list)
    alb: list[np.ndarray] = field(default_factory=list)
    mat: list[np.ndarray] = field(default_factory=list)

    def add(self, pos: np.ndarray, nrm: np.ndarray, alb: np.ndarray, mat: int) -> None:
        """Add ``n`` surfels: pos (n, 3) m, nrm (n, 3), alb (n, 3) or (3,), one material."""
        pos = np.asarray(pos, np.float32).reshape(-1, 3)
        n = len(pos)
        if n == 0:
            return
        self.pos.append(pos)
        self.nrm.append(np.asarray(nrm, np.float32).reshape(-1, 3))
        self.alb.append(np.broadcast_to(np.asarray(alb, np.float32), (n, 3)).copy()
                        if np.ndim(alb) == 1 else np.asarray(alb, np.float32).reshape(-1, 3))
        self.mat.append(np.full(n, mat, np.uint8))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(pos (N, 3), nrm (N, 3), albedo (N, 3), material (N,)); empty arrays if none."""
        if not self.pos:
            z = np.zeros((0, 3), np.float32)
            return z, z, z, np.zeros(0, np.uint8)
        return (np.concatenate(self.pos), np.concatenate(self.nrm),
                np.clip(np.concatenate(self.alb), 0.0, 1.0), np.concatenate(self.mat))
