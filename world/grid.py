"""The ocean grid: virtual targets at cell centres and their prior (SPEC section 2).

Cells are flattened in C order over (ix, iy, iz): ``flat = (ix * ny + iy) * nz + iz``.
Every grid-wide quantity (prior, P_ND, last ping) is one numpy array in that order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from schemas.scenario import GridSpec

__all__ = ["Grid"]


@dataclass(frozen=True)
class Grid:
    nx: int
    ny: int
    nz: int
    cell_x: float
    cell_y: float
    size: tuple[float, float, float]
    depths: np.ndarray  # (nz,) target depth levels, metres (positive down)

    @classmethod
    def from_spec(cls, spec: GridSpec) -> "Grid":
        nx, ny, nz = spec.shape
        return cls(nx, ny, nz, float(spec.cell_m[0]), float(spec.cell_m[1]),
                   tuple(float(s) for s in spec.size_m), np.asarray(spec.depths_m, dtype=float))

    @property
    def n(self) -> int:
        return self.nx * self.ny * self.nz

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.nx, self.ny, self.nz)

    @property
    def xc(self) -> np.ndarray:
        return (np.arange(self.nx) + 0.5) * self.cell_x

    @property
    def yc(self) -> np.ndarray:
        return (np.arange(self.ny) + 0.5) * self.cell_y

    def positions(self) -> np.ndarray:
        """(n, 3) cell centres (x, y, z) with z negative below the surface."""
        x, y, z = np.meshgrid(self.xc, self.yc, -self.depths, indexing="ij")
        return np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)

    def flat_index(self, ix, iy, iz):
        return (np.asarray(ix) * self.ny + np.asarray(iy)) * self.nz + np.asarray(iz)

    def unflat(self, flat):
        flat = np.asarray(flat)
        return flat // (self.ny * self.nz), (flat // self.nz) % self.ny, flat % self.nz

    def column_mean(self, values: np.ndarray) -> np.ndarray:
        """Mean over depth of a flat per-cell array: (nx, ny), the seed's Fig. 8 map."""
        return np.asarray(values).reshape(self.shape).mean(axis=2)

    def prior(self, spec: GridSpec) -> np.ndarray:
        """Flat prior P_T: the uniform AprioriProb raised by any hot spots."""
        p = np.full(self.shape, spec.prior, dtype=float)
        if spec.hotspots:
            X, Y = np.meshgrid(self.xc, self.yc, indexing="ij")
            for h in spec.hotspots:
                bump = spec.prior + (h.p - spec.prior) * np.exp(
                    -((X - h.x_m) ** 2 + (Y - h.y_m) ** 2) / (2.0 * h.radius_m ** 2))
                p = np.maximum(p, bump[:, :, None])
        return p.ravel()

    def false_target_mask(self, spec: GridSpec) -> np.ndarray:
        mask = np.zeros(self.n, dtype=bool)
        for ix, iy, iz in spec.false_targets:
            mask[self.flat_index(ix, iy, iz)] = True
        return mask
