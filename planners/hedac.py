"""HEDAC: heat-equation-driven area coverage (Ivić, Crnković and Mezić, "Ergodicity-based
cooperative multiagent area coverage via a potential field", IEEE Trans. Cybernetics 47(8),
2017), the peer from the literature (SPEC section 11).

The method. The agents' goal density m and their accumulated coverage c leave a residual
e = m - c; its positive part, squared and normalised, is the source s = max(e, 0)^2 / int.
A potential u solves the stationary heat (Helmholtz) equation

    alpha * Laplacian(u) - beta * u = -s     in the area,     du/dn = 0 on its edge,

and every agent moves at its constant speed along grad u at its own position. Heat flows
from where coverage is missing; beta is the cooling that makes far sources count less:
the Green's function decays over the length l = sqrt(alpha / beta), so l sets how global
the agents' view is (small: go to the nearest residual; large: to the biggest mass).
Several agents share the one field natively: each agent's coverage lowers the source
where it has been, so the others are pulled elsewhere.

Here. The residual is what is left to find: the P_ND field the vessel senses (the global
map, or its own with sharing ``none``), its mean over depth per grid column, so that the
ping's Bayes update is the coverage action (mean P_ND is what t90 measures). The source is
s = P_ND_col^exponent (exponent 2 as the paper's square), normalised to mean 1. Vessels
decide in id order; with a shared map each one sees the source as the earlier vessels'
predicted next pings (the world's own filter, Pd and Bayes update, as the greedy planner
predicts) will leave it, so vessels leaving together are pushed apart by the field itself
rather than by a separation rule. The heading is grad u at the vessel's position; the
request is corrected for the filter's inertia (:func:`planners.lawnmower.inertia_request`)
and then goes through the world's environment filter like every planner's.

The solve. On the grid of columns (cells of hx x hy, cell-centred) the 5-point Laplacian
with Neumann (mirror) boundaries is diagonal in the DCT-II basis: mode (k, l) has the
eigenvalue -(4/hx^2) sin^2(pi k / 2 nx) - (4/hy^2) sin^2(pi l / 2 ny). So
u_hat = s_hat / (beta - alpha * eigenvalue), two small matrix products each way (the
orthonormal DCT matrices are built once per grid). The gradient at an arbitrary point is
that of the cosine series through the solved values (exact at cell centres, smooth in
between, zero normal derivative on the edge).

The sensor. The paper's agents sense a small disk; a sonar here clears a swath W of 6-12
km, comparable with the area. Steering by grad u at the vessel's point pulls it to the
nearest residual, which its own swath will sweep anyway whichever way it turns, so the
gradient is taken of u smoothed by the sensor's footprint: a Gaussian of
sigma = ``footprint_factor`` x W / 2 (the heading that raises the potential under the
footprint most). A Gaussian is diagonal in the cosine basis (mirror boundaries), so this
is one factor per mode; ``footprint_factor = 0`` is the paper's point gradient.
``own_ping`` (off by default) instead clears the vessel's next ping ahead from the source.

Parameters. The length l is tied to the sonar: by default l = ``length_factor`` x the
sweep width W (:func:`world.sweep.sweep_width`), capped at the area's diagonal; then
beta = 1 / l^2 and alpha = 1 (only l = sqrt(alpha / beta) changes the headings). The
defaults (l = 0.7 W, sigma = 0.5 W / 2, exponent 2) were tuned on scenarios held out
of the bench suite (docs/notes-bench.md).
"""

from __future__ import annotations

import math

import numpy as np

from planners.base import Planner, sonar_choice
from planners.lawnmower import inertia_request
from world.bayes import bayes_no_detection
from world.physics import Move, filter_move

__all__ = ["HedacPlanner", "dct_basis", "neumann_eigenvalues", "solve_potential", "Potential"]


def dct_basis(n: int) -> np.ndarray:
    """Orthonormal DCT-II matrix C (n x n): C[k, i] = a_k cos(pi k (i + 1/2) / n)."""
    k = np.arange(n)[:, None]
    i = np.arange(n)[None, :]
    c = np.cos(np.pi * k * (i + 0.5) / n) * math.sqrt(2.0 / n)
    c[0] /= math.sqrt(2.0)
    return c


def neumann_eigenvalues(n: int, h: float) -> np.ndarray:
    """Eigenvalues of the 1-D cell-centred Neumann second difference, per DCT-II mode."""
    return -4.0 / (h * h) * np.sin(np.pi * np.arange(n) / (2.0 * n)) ** 2


class Potential:
    """The solved potential on an (nx, ny) grid of cells hx x hy: values at cell centres
    and the cosine-series gradient anywhere in [0, nx hx] x [0, ny hy]."""

    def __init__(self, coeffs: np.ndarray, hx: float, hy: float):
        self.coeffs = coeffs  # (nx, ny) DCT-II coefficients of u
        self.nx, self.ny = coeffs.shape
        self.hx, self.hy = float(hx), float(hy)
        self.lx, self.ly = self.nx * self.hx, self.ny * self.hy

    def values(self) -> np.ndarray:
        return dct_basis(self.nx).T @ self.coeffs @ dct_basis(self.ny)

    def _basis(self, n: int, length: float, x: float):
        k = np.arange(n)
        a = np.full(n, math.sqrt(2.0 / n))
        a[0] = math.sqrt(1.0 / n)
        w = np.pi * k / length
        return a * np.cos(w * x), -a * w * np.sin(w * x)

    def gradient(self, x: float, y: float) -> np.ndarray:
        cx, dx = self._basis(self.nx, self.lx, x)
        cy, dy = self._basis(self.ny, self.ly, y)
        return np.array([dx @ self.coeffs @ cy, cx @ self.coeffs @ dy])


def solve_potential(source: np.ndarray, hx: float, hy: float, alpha: float, beta: float,
                    bases: tuple | None = None) -> Potential:
    """alpha * Lap(u) - beta * u = -source with du/dn = 0 (5-point Laplacian, cell-centred)."""
    nx, ny = source.shape
    cx, cy = bases if bases is not None else (dct_basis(nx), dct_basis(ny))
    lam = neumann_eigenvalues(nx, hx)[:, None] + neumann_eigenvalues(ny, hy)[None, :]
    s_hat = cx @ source @ cy.T
    return Potential(s_hat / (beta - alpha * lam), hx, hy)


class HedacPlanner(Planner):
    name = "hedac"

    def __init__(self, length_m: float | None = None, length_factor: float = 0.7, exponent: float = 2.0,
                 predict_others: bool = True, compensate_inertia: bool = True, footprint_factor: float = 0.5,
                 own_ping: bool = False, sonar_depth_m: float | str | None = None):
        """``sonar_depth_m``: see :func:`planners.base.sonar_choice` (None: the vessels' own)."""
        self.sonar_depth_m = sonar_depth_m
        self.footprint_factor = float(footprint_factor)
        self.own_ping = bool(own_ping)
        self.footprint_m = 0.0
        self._smooth = None
        self.length_m = length_m
        self.length_factor = float(length_factor)
        self.exponent = float(exponent)
        self.predict_others = bool(predict_others)
        self.compensate = bool(compensate_inertia)
        self.sweep_width_m: float | None = None
        self.alpha = 1.0
        self.beta: float | None = None
        self._bases = None
        self.last: dict[str, dict] = {}

    def reset(self, world) -> None:
        g = world.grid
        self.depth, width = sonar_choice(world, self.sonar_depth_m)
        if width is not None:
            self.sweep_width_m = width
        if self.length_m is None:
            from world.sweep import sweep_width

            if self.sweep_width_m is None:
                self.sweep_width_m = sweep_width(world).width_m
            self.length_m = min(self.length_factor * self.sweep_width_m, math.hypot(g.size[0], g.size[1]))
        self.beta = 1.0 / self.length_m ** 2
        self._bases = (dct_basis(g.nx), dct_basis(g.ny))
        if self.footprint_factor > 0:
            if self.sweep_width_m is None:
                from world.sweep import sweep_width

                self.sweep_width_m = sweep_width(world).width_m
            self.footprint_m = self.footprint_factor * self.sweep_width_m / 2.0
            kx = np.pi * np.arange(g.nx) / (g.nx * g.cell_x)
            ky = np.pi * np.arange(g.ny) / (g.ny * g.cell_y)
            self._smooth = np.exp(-0.5 * self.footprint_m ** 2 * (kx[:, None] ** 2 + ky[None, :] ** 2))
        self.last = {}

    def source(self, world, p_map: np.ndarray) -> np.ndarray:
        """s = (mean P_ND over depth per column) ** exponent, normalised to mean 1."""
        col = np.clip(world.grid.column_mean(p_map), 0.0, None) ** self.exponent
        m = float(col.mean())
        return col / m if m > 0 else col

    def potential(self, world, p_map: np.ndarray) -> Potential:
        g = world.grid
        pot = solve_potential(self.source(world, p_map), g.cell_x, g.cell_y, self.alpha, self.beta, self._bases)
        if self._smooth is not None:
            pot.coeffs = pot.coeffs * self._smooth
        return pot

    def _decide(self, vid: str, world, p_map: np.ndarray) -> Move:
        st = world.vessels[vid]
        if self.own_ping:
            ahead = filter_move(st, Move(st.velocity[:2], self.sonar_depth(st)), world.step_m, world.inertia,
                                world.grid.size, world.table.sonar_depths)
            idx, pd = world.ping_pd(ahead)
            p_map = p_map.copy()
            p_map[idx] = bayes_no_detection(p_map[idx], pd, world.pfa)
        pot = self.potential(world, p_map)
        grad = pot.gradient(st.position[0], st.position[1])
        n = float(np.hypot(*grad))
        if n > 1e-12 * max(1.0, float(np.abs(pot.coeffs).max())):
            u = grad / n
        else:  # a flat field (nothing left, or an exact saddle): hold the heading
            h = math.radians(st.heading_deg)
            u = np.array([math.cos(h), math.sin(h)])
        self.last[vid] = {"iteration": world.iteration, "gradient": grad, "heading_deg": math.degrees(math.atan2(u[1], u[0]))}
        r = inertia_request(u, st.velocity[:2], world.step_m, world.inertia) if self.compensate else u
        return Move(velocity=(float(r[0] * world.step_m), float(r[1] * world.step_m)), sonar_depth_m=self.sonar_depth(st))

    def decide(self, vid: str, stim, world) -> Move:
        return self._decide(vid, world, world.view(vid))

    def moves(self, world) -> dict[str, Move]:
        if world.sharing == "none" or not self.predict_others or len(world.active) < 2:
            return super().moves(world)
        scratch = world.p_global.copy()
        out = {}
        for vid in sorted(world.active):
            move = self._decide(vid, world, scratch)
            st = filter_move(world.vessels[vid], move, world.step_m, world.inertia, world.grid.size,
                             world.table.sonar_depths)
            idx, pd = world.ping_pd(st)
            if idx.size:
                scratch[idx] = bayes_no_detection(scratch[idx], pd, world.pfa)
            out[vid] = move
        return out

    def params(self) -> dict:
        return {"alpha": self.alpha, "beta": self.beta, "length_m": self.length_m, "sonar_depth_m": self.depth,
                "length_factor": self.length_factor, "sweep_width_m": self.sweep_width_m,
                "exponent": self.exponent, "predict_others": self.predict_others,
                "footprint_factor": self.footprint_factor, "footprint_sigma_m": self.footprint_m,
                "own_ping": self.own_ping,
                "source": "mean P_ND over depth per column ** exponent, normalised to mean 1",
                "solver": "DCT-II (Neumann) spectral solve of the 5-point Laplacian"}
