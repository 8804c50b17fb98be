"""The signal-excess table in the seed's CASS layout: what every sonar model produces.

An :class:`SETable` holds SE (dB, for a 0 dB target) on the grid of the seed's CASS
runs (Appendix B, initdata.m): platform positions (x, y), sonar depths, four receive
azimuths (0 N, 90 W, 180 S, 270 E: counter-clockwise from north) and, per row, a
range x target-depth grid. The models (:mod:`world.sonar.analytic`, :mod:`world.sonar.pe`,
:mod:`world.sonar.cass`) import it from here; :mod:`world.sonar.factory` picks one.

Lookups follow SPEC section 12: the table's azimuth is the absolute bearing from the
platform to the target (the listing used the relative angle); the nearest platform
position, sonar depth, azimuth and target depth are used and range is interpolated.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
import numpy as np

__all__ = ["SETable", "platform_axis"]


def platform_axis(size_m: float, spacing_m: float) -> np.ndarray:
    """Platform positions every ``spacing_m`` centred in their strip (2, 6, 10, 14 km)."""
    n = max(1, int(round(size_m / spacing_m)))
    step = size_m / n
    return (np.arange(n) + 0.5) * step


@dataclass
class SETable:
    platform_x: np.ndarray  # (npx,)
    platform_y: np.ndarray  # (npy,)
    sonar_depths: np.ndarray  # (nsd,)
    azimuths_deg: np.ndarray  # (naz,) counter-clockwise from north, evenly spaced
    ranges: np.ndarray  # (nr,) evenly spaced, metres
    depths: np.ndarray  # (nd,) target depths, metres
    se: np.ndarray  # (npx, npy, nsd, naz, nr, nd) dB
    source: str = "analytic"

    def __post_init__(self):
        expect = (len(self.platform_x), len(self.platform_y), len(self.sonar_depths),
                  len(self.azimuths_deg), len(self.ranges), len(self.depths))
        if self.se.shape != expect:
            raise ValueError(f"SE array has shape {self.se.shape}, axes say {expect}")
        if not np.all(np.isfinite(self.se)):
            raise ValueError("SE table holds non-finite values")

    @classmethod
    def checked(cls, se_min: float | None = None, se_max: float | None = None, **fields) -> "SETable":
        """A table of arrays that were checked when the table was built (a speculation
        worker's read-only map of its agent process's table): the axes must fit the SE
        array, but its values are not read again (a pass over the whole of it), nor for
        its extremes when the builder's ``se_min`` and ``se_max`` are given."""
        unknown = sorted(set(fields) - set(cls.__dataclass_fields__))
        if unknown:
            raise ValueError(f"an SE table has no field {unknown[0]!r}")
        t = object.__new__(cls)
        for name in cls.__dataclass_fields__:
            if name in fields:
                setattr(t, name, fields[name])
            elif name != "source":
                raise ValueError(f"an SE table needs {name}")
            else:
                t.source = "analytic"
        expect = (len(t.platform_x), len(t.platform_y), len(t.sonar_depths), len(t.azimuths_deg), len(t.ranges),
                  len(t.depths))
        if t.se.shape != expect:
            raise ValueError(f"SE array has shape {t.se.shape}, axes say {expect}")
        if se_min is not None:
            t.se_min = float(se_min)
        if se_max is not None:
            t.se_max = float(se_max)
        return t

    @cached_property
    def se_min(self) -> float:
        """The least SE (one pass over the table, then kept: a table is not changed once built)."""
        return float(self.se.min())

    @cached_property
    def se_max(self) -> float:
        return float(self.se.max())

    @cached_property
    def sonar_depth_class(self) -> np.ndarray:
        """(nsd,) for each sonar depth the index of the first one whose SE equals it
        everywhere: the same sonar for every target, so no planner can tell them apart
        (computed once per table, a pass over it)."""
        out = np.arange(len(self.sonar_depths))
        for k in range(len(out)):
            for j in range(k):
                if out[j] == j and np.array_equal(self.se[:, :, k], self.se[:, :, j]):
                    out[k] = j
                    break
        out.setflags(write=False)
        return out

    def nearest(self, axis: np.ndarray, value) -> np.ndarray:
        axis = np.asarray(axis)
        return np.abs(np.asarray(value, dtype=float)[..., None] - axis).argmin(axis=-1)

    def depth_index(self, target_depth_m) -> np.ndarray:
        return self.nearest(self.depths, np.abs(target_depth_m))

    def sonar_depth_index(self, sonar_depth_m: float) -> int:
        return int(self.nearest(self.sonar_depths, sonar_depth_m))

    def azimuth_index(self, bearing_math_deg) -> np.ndarray:
        """Bearing measured counter-clockwise from east (atan2) to the table's azimuth."""
        az = np.mod(np.asarray(bearing_math_deg, dtype=float) - 90.0, 360.0)
        step = 360.0 / len(self.azimuths_deg)
        return np.mod(np.rint((az - self.azimuths_deg[0]) / step).astype(int), len(self.azimuths_deg))

    def column_bins(self, x, y, sonar_depth_m, counts, bearing_math_deg, range_m):
        """What a lookup finds before it gathers, for water columns: (flat index into the
        table of the lower range bin at target depth index 0, 1 - w, w the upper bin's
        weight) of each column, platform k (at x[k], y[k], sonar_depth_m[k]) for the next
        ``counts[k]`` columns (bearing, range). Found once, so that any subset of the
        columns can be gathered later (:meth:`gather_columns`)."""
        ix = self.nearest(self.platform_x, np.asarray(x, dtype=float))
        iy = self.nearest(self.platform_y, np.asarray(y, dtype=float))
        isd = self.nearest(self.sonar_depths, np.asarray(sonar_depth_m, dtype=float))
        ia = self.azimuth_index(bearing_math_deg)
        i0, w = self._range_bins(range_m)
        _, ny, nsd, naz, nr, nd = self.se.shape
        platform = ((ix * ny + iy) * nsd + isd) * (naz * nr * nd)
        flat = (ia * nr + i0) * nd + (platform[0] if len(counts) == 1 else np.repeat(platform, counts))
        return flat, 1.0 - w, w

    def gather_columns(self, flat, w1, w, depth_idx) -> np.ndarray:
        """(n, len(depth_idx)) SE of n water columns at the target depth indices
        ``depth_idx``, from their :meth:`column_bins`: element by element the operations
        and numbers of :meth:`lookup`, so the same values."""
        _, ny, nsd, naz, nr, nd = self.se.shape
        depth_idx = np.asarray(depth_idx)
        if not self.se.flags.c_contiguous:  # no flat view: the same entries by their indices
            block, off = np.divmod(flat, naz * nr * nd)
            ix, iy, isd = np.unravel_index(block, (self.se.shape[0], ny, nsd))
            ia, i0 = np.divmod(off // nd, nr)
            at = (ix[:, None], iy[:, None], isd[:, None], ia[:, None])
            return self.se[(*at, i0[:, None], depth_idx)] * w1[:, None] + self.se[(*at, i0[:, None] + 1, depth_idx)] * w[:, None]
        f = flat[:, None] + depth_idx
        se = self.se.reshape(-1)
        return se.take(f) * w1[:, None] + se.take(f + nd) * w[:, None]

    def lookup(self, x: float, y: float, sonar_depth_m: float, bearing_math_deg, range_m,
               depth_idx) -> np.ndarray:
        """SE for targets at (bearing, horizontal range, depth index) from a platform at (x, y)."""
        ix = int(self.nearest(self.platform_x, x))
        iy = int(self.nearest(self.platform_y, y))
        block = self.se[ix, iy, self.sonar_depth_index(sonar_depth_m)]  # (naz, nr, nd)
        ia = self.azimuth_index(bearing_math_deg)
        i0, w = self._range_bins(range_m)
        return block[ia, i0, depth_idx] * (1.0 - w) + block[ia, i0 + 1, depth_idx] * w

    def _range_bins(self, range_m) -> tuple[np.ndarray, np.ndarray]:
        """(lower range bin, weight of the upper one) of each range: linear interpolation
        between the table's evenly spaced ranges, clipped to them."""
        r0, dr = self.ranges[0], self.ranges[1] - self.ranges[0]
        # clipped to the table's ranges (np.minimum of np.maximum: np.clip's values without its wrapper)
        fr = np.minimum(np.maximum((np.asarray(range_m, dtype=float) - r0) / dr, 0.0), len(self.ranges) - 1.0)
        i0 = np.minimum(fr.astype(int), len(self.ranges) - 2)
        return i0, fr - i0
