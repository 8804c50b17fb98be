"""The ``analytic`` sonar model: the active sonar equation over a mildly varying ocean.

SE = SL - 2 TL(r, z_t; z_s, env) + TS - (NL - DI) - DT, TS = 0 dB (Appendix B).

TL (one way, dB) = 20 log10 r + a(f) r + L_layer + L_bottom, where
- 20 log10 r: spherical spreading (Urick, *Principles of Underwater Sound*, 3rd ed.,
  ch. 5); a deliberately conservative choice for a 200 m deep ocean.
- a(f): Thorp's absorption, dB/km with f in kHz,
  0.11 f^2/(1+f^2) + 44 f^2/(4100+f^2) + 2.75e-4 f^2 + 0.003 (Thorp 1967; Urick eq. 5.9).
  About 0.24 dB/km at the default 3.5 kHz.
- L_layer: the mixed-layer/thermocline term. A sonar and a target on opposite sides of
  the layer lose up to 4 dB one way, growing over the first 2 km of range (the
  below-layer shadow, Urick ch. 6). The layer depth varies over the area by
  ``mixed_layer_variation_m`` around ``mixed_layer_m`` and is read at the midpoint of
  the path, so performance depends on position and look direction.
- L_bottom: extra loss in shallower water, up to 0.5 dB/km where the water depth is at
  its minimum (``water_depth_m`` +- ``water_depth_variation_m``), none where deepest.

Defaults (schemas.scenario.SonarSpec): SL 220 dB re 1 uPa at 1 m (towed active
sources, e.g. LFAS-class, 215-230 dB); ambient noise spectrum level 60 dB re 1 uPa^2/Hz
at 3.5 kHz (Wenz/Knudsen curves, sea state 3) over a 100 Hz band, NL = 80 dB;
DI = 20 dB (a 20 m line array at 3.5 kHz, DI ~ 10 log10(2 L / lambda)); DT = 12 dB (the
seed's operating point). With them SE is about +7 dB at 3 km and -6 dB at 6 km
broadside above the layer. They are fixed for every planner.
"""

from __future__ import annotations

import numpy as np

from schemas.scenario import Scenario
from world.sonar.table import SETable, platform_axis

__all__ = ["AnalyticSonar", "thorp_db_per_km", "mixed_layer_depth", "water_depth"]

AZIMUTHS = np.array([0.0, 90.0, 180.0, 270.0])
#: table values computed per slice of platform rows (about 16 MB of float64)
_SLICE_VALUES = 2_000_000


def thorp_db_per_km(f_hz: float) -> float:
    f = f_hz / 1000.0
    f2 = f * f
    return 0.11 * f2 / (1 + f2) + 44 * f2 / (4100 + f2) + 2.75e-4 * f2 + 0.003


def mixed_layer_depth(x, y, scenario: Scenario):
    sx, sy, _ = scenario.grid.size_m
    s = scenario.sonar
    return s.mixed_layer_m + s.mixed_layer_variation_m * np.sin(2 * np.pi * x / sx) * np.cos(np.pi * y / sy)


def water_depth(x, y, scenario: Scenario):
    sx, sy, _ = scenario.grid.size_m
    s = scenario.sonar
    return s.water_depth_m + s.water_depth_variation_m * np.cos(np.pi * x / sx + 0.7) * np.sin(np.pi * y / sy + 0.3)


class AnalyticSonar:
    name = "analytic"

    def table(self, scenario: Scenario) -> SETable:
        s = scenario.sonar
        sx, sy, _ = scenario.grid.size_m
        px = platform_axis(sx, s.platform_spacing_m)
        py = platform_axis(sy, s.platform_spacing_m)
        zs = np.asarray(s.sonar_depths_m, dtype=float)
        ranges = s.range_step_m * (np.arange(s.n_ranges) + 0.5)
        depths = s.depth_step_m * (np.arange(s.n_depths) + 1.0)

        shape = (len(px), len(py), len(zs), len(AZIMUTHS), len(ranges), len(depths))
        se = np.empty(shape)
        # a few platform rows at a time: the temporaries of one slice (TL, the layer test,
        # the path midpoints) stay small beside the table (a 256 x 256 km area's table is
        # 409 MB; built whole, its temporaries took 1.28 GB); every value is the same
        per_row = int(np.prod(shape[1:]))
        rows = max(1, _SLICE_VALUES // max(per_row, 1))
        for i in range(0, len(px), rows):
            se[i:i + rows] = self._se(scenario, px[i:i + rows], py, zs, ranges, depths)
        return SETable(px, py, zs, AZIMUTHS.copy(), ranges, depths, se, source="analytic")

    @staticmethod
    def _se(scenario: Scenario, px, py, zs, ranges, depths) -> np.ndarray:
        """SE (px, py, zs, az, r, zt) for these platform positions."""
        s = scenario.sonar
        sx, sy, _ = scenario.grid.size_m
        # broadcast axes: (px, py, zs, az, r, zt)
        PX = px[:, None, None, None, None, None]
        PY = py[None, :, None, None, None, None]
        ZS = zs[None, None, :, None, None, None]
        # azimuth counter-clockwise from north -> unit vector (east, north)
        az = np.deg2rad(AZIMUTHS)[None, None, None, :, None, None]
        ux, uy = -np.sin(az), np.cos(az)
        R = ranges[None, None, None, None, :, None]
        ZT = depths[None, None, None, None, None, :]
        mx = np.clip(PX + ux * R / 2, 0, sx)
        my = np.clip(PY + uy * R / 2, 0, sy)

        tl = 20.0 * np.log10(np.maximum(R, 1.0)) + thorp_db_per_km(s.frequency_hz) * R / 1000.0
        mld = mixed_layer_depth(mx, my, scenario)
        across = (ZS < mld) != (ZT < mld)
        tl = tl + np.where(across, 4.0 * np.minimum(1.0, R / 2000.0), 0.0)
        wd = water_depth(mx, my, scenario)
        if s.water_depth_variation_m > 0:
            deepest = s.water_depth_m + s.water_depth_variation_m
            shallow = np.clip((deepest - wd) / (2.0 * s.water_depth_variation_m), 0.0, 1.0)
            tl = tl + 0.5 * shallow * R / 1000.0

        nl = s.noise_spectrum_level_db + 10.0 * np.log10(s.bandwidth_hz)
        se = s.source_level_db - 2.0 * tl - (nl - s.directivity_index_db) - s.detection_threshold_db
        return se

