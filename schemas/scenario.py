"""Scenario model: everything a run depends on, validated by pydantic.

A scenario file (TOML or JSON) is parsed into :class:`Scenario`. Defaults are the
dissertation's (SPEC sections 2-9); every section of the file is optional.
Validation errors name the field and the file (see :func:`world.scenarios.load_scenario`).
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

__all__ = [
    "GridSpec",
    "Hotspot",
    "SonarSpec",
    "VesselSpec",
    "PhysicsSpec",
    "SensingSpec",
    "OrgSpec",
    "SpeculationSpec",
    "RunSpec",
    "Scenario",
    "DIRECTIONAL_GAIN_DB",
    "SEPARATION_RULES",
]

#: Directional gain of the hydrophone array (dB) at 0, 10, ..., 90 degrees between the
#: heading and the bearing to the target (Initdata.m, SensorDirectionalGain).
DIRECTIONAL_GAIN_DB = [-9.3, -5.2, -2.8, -1.3, -0.2, 0.5, 0.9, 1.2, 1.5, 1.7]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=False, validate_assignment=True)


class Hotspot(_Model):
    """A Gaussian bump of prior probability centred at (x, y)."""

    x_m: float
    y_m: float
    radius_m: float = Field(gt=0)
    p: float = Field(ge=0, le=0.999)


class GridSpec(_Model):
    """The searched volume and its virtual targets (SPEC section 2)."""

    size_m: tuple[float, float, float] = (16000.0, 16000.0, 195.0)
    cell_m: tuple[float, float] = (1000.0, 1000.0)
    #: target depth levels; the code's 4 by default, the text's 13 (every 15 m) works too
    depths_m: list[float] = [30.0, 70.0, 110.0, 150.0]
    prior: float = Field(0.7, gt=0, lt=1)
    hotspots: list[Hotspot] = []
    #: cells [ix, iy, iz] whose return-signal property RxSS is set (Pd = 0)
    false_targets: list[tuple[int, int, int]] = []

    @field_validator("size_m")
    @classmethod
    def _positive_size(cls, v):
        if min(v) <= 0:
            raise ValueError("every side of the volume must be positive")
        return v

    @field_validator("cell_m")
    @classmethod
    def _positive_cell(cls, v):
        if min(v) <= 0:
            raise ValueError("cell sizes must be positive")
        return v

    @field_validator("depths_m")
    @classmethod
    def _depths(cls, v):
        if not v:
            raise ValueError("at least one depth level is needed")
        if any(d < 0 for d in v) or sorted(v) != list(v) or len(set(v)) != len(v):
            raise ValueError("depth levels must be non-negative and strictly increasing")
        return v

    @model_validator(mode="after")
    def _fits(self):
        nx, ny = self.shape[:2]
        if nx < 1 or ny < 1:
            raise ValueError("the cell size is larger than the area")
        if self.depths_m[-1] > self.size_m[2]:
            raise ValueError(f"depth level {self.depths_m[-1]} m is below the volume's {self.size_m[2]} m")
        for ft in self.false_targets:
            if not (0 <= ft[0] < nx and 0 <= ft[1] < ny and 0 <= ft[2] < len(self.depths_m)):
                raise ValueError(f"false target {list(ft)} is outside the grid {nx}x{ny}x{len(self.depths_m)}")
        return self

    @property
    def shape(self) -> tuple[int, int, int]:
        return (
            int(round(self.size_m[0] / self.cell_m[0])),
            int(round(self.size_m[1] / self.cell_m[1])),
            len(self.depths_m),
        )


class SonarSpec(_Model):
    """Sonar performance model and detection (SPEC section 2).

    ``analytic`` constants are plausible values for a towed active sonar at a few kHz;
    their sources are given in :mod:`world.sonar.analytic`. The ``pe`` model's ocean,
    reverberation and numerics are described in :mod:`world.sonar.environment`,
    :mod:`world.sonar.equation` and :mod:`world.sonar.pe`.
    """

    model: Literal["analytic", "pe", "table"] = "analytic"
    #: CASS-layout table file, for ``model = "table"``
    table_path: str | None = None
    frequency_hz: float = Field(3500.0, gt=0)
    source_level_db: float = 220.0
    noise_spectrum_level_db: float = 60.0
    bandwidth_hz: float = Field(100.0, gt=0)
    directivity_index_db: float = 20.0
    detection_threshold_db: float = 12.0
    #: reverberation: scattering strength of the bottom (dB), used by the ``pe`` model
    bottom_scattering_db: float = -30.0
    pulse_length_s: float = Field(0.1, gt=0)
    #: sonar depths tabulated (m) and the SE table's platform grid spacing (m)
    sonar_depths_m: list[float] = [10.0, 30.0, 50.0, 70.0, 90.0, 110.0, 130.0, 150.0]
    platform_spacing_m: float = Field(4000.0, gt=0)
    range_step_m: float = Field(500.0, gt=0)
    n_ranges: int = Field(30, ge=2)
    depth_step_m: float = Field(15.0, gt=0)
    n_depths: int = Field(13, ge=1)
    #: environment of the analytic and pe models
    mixed_layer_m: float = Field(60.0, gt=0)
    mixed_layer_variation_m: float = Field(20.0, ge=0)
    water_depth_m: float = Field(230.0, gt=0)
    water_depth_variation_m: float = Field(30.0, ge=0)
    #: ``pe`` model water column: conservative temperature in the mixed layer and below
    #: the thermocline (deg C), thermocline thickness, practical salinity and latitude
    #: (for pressure), turned into sound speed with TEOS-10 (:mod:`world.sonar.environment`)
    surface_temperature_c: float = Field(16.0, ge=-2, le=40)
    deep_temperature_c: float = Field(10.0, ge=-2, le=40)
    thermocline_thickness_m: float = Field(80.0, gt=0)
    salinity_psu: float = Field(35.0, ge=0, le=42)
    latitude_deg: float = Field(36.0, ge=-90, le=90)
    #: a measured profile [[depth m, sound speed m/s], ...] used everywhere instead of
    #: the temperature/salinity model (then the mixed layer does not vary over the area)
    sound_speed_profile: list[tuple[float, float]] | None = None
    #: ``pe`` model seabed: a sediment half-space, sand by default (Jensen et al.,
    #: *Computational Ocean Acoustics*, 2nd ed., table 1.3)
    sediment_sound_speed_mps: float = Field(1650.0, gt=0)
    sediment_density_gcc: float = Field(1.9, gt=0)
    sediment_attenuation_db_per_wavelength: float = Field(0.8, ge=0)
    #: ``pe`` reverberation: ``lambert`` reads bottom_scattering_db as Lambert's 10 log mu
    #: (S_b = 10 log mu + 10 log sin^2 grazing), ``constant`` as S_b itself; the receive
    #: beam's horizontal width sets the scattering area (:mod:`world.sonar.equation`)
    bottom_scattering_law: Literal["lambert", "constant"] = "lambert"
    beamwidth_deg: float = Field(1.0, gt=0, le=360)
    #: ``pe`` numerics (:mod:`world.sonar.pe`): depth and range steps in wavelengths,
    #: Pade terms, and the range step of sound-speed and bathymetry updates along a path
    pe_dz_wavelengths: float = Field(0.2, gt=0, le=1)
    pe_dr_wavelengths: float = Field(20.0, gt=0)
    pe_pade_terms: int = Field(8, ge=1, le=10)
    pe_env_step_m: float = Field(1000.0, gt=0)
    #: target strength distribution: Gaussian (mean, sigma) in dB
    ts_mean_db: float = 0.0
    ts_sigma_db: float = Field(6.0, gt=0)
    pd_cap: float = Field(0.99, gt=0, le=1)
    pfa: float = Field(1e-5, gt=0, lt=1)
    directional_gain_db: list[float] = DIRECTIONAL_GAIN_DB

    @field_validator("directional_gain_db")
    @classmethod
    def _gain(cls, v):
        if len(v) != 10:
            raise ValueError("the directional gain needs 10 values, for 0, 10, ..., 90 degrees")
        return v

    @field_validator("sound_speed_profile")
    @classmethod
    def _ssp(cls, v):
        if v is None:
            return v
        if len(v) < 2:
            raise ValueError("a sound-speed profile needs at least two [depth, speed] points")
        z = [p[0] for p in v]
        if z[0] < 0 or any(b <= a for a, b in zip(z, z[1:])):
            raise ValueError("sound-speed profile depths must be non-negative and strictly increasing")
        if any(not 1300.0 <= p[1] <= 1800.0 for p in v):
            raise ValueError("sound speeds must lie between 1300 and 1800 m/s")
        return v

    @model_validator(mode="after")
    def _table(self):
        if self.model == "table" and not self.table_path:
            raise ValueError("model 'table' needs table_path")
        return self


class VesselSpec(_Model):
    id: str = Field(pattern=r"^[A-Za-z0-9_-]{1,32}$")
    start_m: tuple[float, float, float] | None = None
    heading_deg: float | None = None
    sonar_depth_m: float | None = None


class PhysicsSpec(_Model):
    """The environment filter (Decision.m, envFilter)."""

    speed_mps: float = Field(4.44, gt=0)  # 10 knots
    dt_s: float = Field(90.0, gt=0)
    #: weight of the previous velocity in v = (1 - w) v_req + w v_prev
    inertia: float = Field(0.6, ge=0, lt=1)

    @property
    def step_m(self) -> float:
        return self.speed_mps * self.dt_s


class SensingSpec(_Model):
    t_physical_m: float = Field(3000.0, gt=0)
    t_virtual_m: float = Field(16000.0, gt=0)
    #: sharing map or map+rules: a vessel senses the map as the other vessels' next pings
    #: will leave it (their claims: each keeps its course), not only as it is now
    claims: bool = True
    #: the claims hold each other vessel's next ``claims_steps`` pings (keeping its course)
    claims_steps: int = Field(1, ge=1, le=50)
    #: sharing none: a vessel's own sensors detect the other vessels within T_physical
    #: (false: vessels that cannot see each other, which know nothing of the others). With
    #: a shared map the fleet's positions come over the link, whatever this says
    sense_other_vessels: bool = True

    @model_validator(mode="after")
    def _order(self):
        if self.t_virtual_m < self.t_physical_m:
            raise ValueError("t_virtual_m must be at least t_physical_m")
        return self


#: the default separation instincts: full repulsion from a searcher on top of the ORG,
#: none from one a sweep width away; Eq. 3 interpolates between the two
SEPARATION_RULES = ["vessel: IF dist IS 0 THEN ddist IS large_pos",
                    "vessel: IF dist IS sweep_width THEN ddist IS zero"]


#: the seed's long-term rule (LongTerm.m): a remembered goal of high P_ND attracts
SEED_LONGTERM_RULE = "IF prob IS large_pos THEN ddist IS large_neg INTENT dprob IS large_neg"
#: the designer's long-term rule: goals attract most just beyond the sensor's reach, so
#: the nearer unfinished water is taken before the far (docs/notes-search.md section 10)
LONGTERM_RULE = "IF prob IS large_pos AND dist IS t_physical THEN ddist IS large_neg INTENT dprob IS large_neg"


class OrgSpec(_Model):
    """The ORG's parameters (SPEC sections 4-9)."""

    num_objects: int = Field(10, ge=1, le=500)
    min_rt_stimuli: int = Field(2, ge=0)
    max_rt_clusters: int = Field(10, ge=1)
    max_lt_clusters: int = Field(5, ge=1)
    expansion_threshold: float = Field(0.9, gt=0, le=1)
    expansion_decay: float = Field(0.01, ge=0, lt=1)
    learn_constraints: bool = True
    self_reflect: bool = True
    dynamic_lt_goals: bool = True
    #: a stimulus with a registered return (RXSS: a false target, whose P_ND no ping can
    #: reduce, SPEC section 2) does not become a dynamic long-term goal: such a goal is
    #: never achieved, so it would never stop attracting (docs/notes-search.md section 20)
    goals_skip_returns: bool = True
    #: while the ORG's attention is weak (its best winner fires below this), the dynamic
    #: long-term goal is the most probable stimulus beyond T_physical (the highest PROB),
    #: not the best-ranked one: in the tail the winners are poor cells at the sonar's
    #: fringe and the rich water lies farther off (docs/notes-search.md section 23);
    #: 0: always the best-ranked (the seed, VI.C.1)
    goal_by_prob_below: float = Field(0.2, ge=0, le=1)
    #: a remembered goal attracts while its membership to a long-term rule is at least this
    lt_min_membership: float = Field(0.1, ge=0, le=1)
    #: a stimulus reacts (joins the ranking) only if a rule fires on it at least this strongly
    min_firing: float = Field(0.0, ge=0, le=1)
    #: PROB of a stimulus (and of a remembered goal) is its P_ND relative to the highest
    #: P_ND the ORG knows of: "P_ND is VERY LARGE" means as large as anything left to find
    #: (docs/notes-search.md); off: the seed's absolute P_ND
    relative_prob: bool = True
    #: separation instincts: other searchers are sensed as stimuli of type ``vessel`` (the
    #: other vessels within T_virtual and, with ``boundary_images``, the ORG's own mirror
    #: image in each edge of the area) and react through ``separation_rules``; their
    #: effects are summed (docs/notes-search.md)
    separation: bool = True
    boundary_images: bool = True
    separation_rules: list[str] = SEPARATION_RULES
    #: membership / reaction variants: "text" (default) or "listing" (SPEC section 12)
    variant: Literal["text", "listing"] = "text"
    #: rules in the rule language of SPEC section 6. The defaults are the designer's
    #: reduction instinct, edge instinct and long-term rule (docs/notes-search.md sections
    #: 10 and 13); the paper-fig scenarios pin the seed's (``instinct1``-``3``,
    #: SEED_LONGTERM_RULE)
    instincts: list[str] = ["instinct4", "edge"]
    longterm_rules: list[str] = [LONGTERM_RULE]
    #: long-term rules for an idle ORG: while fewer than ``min_rt_stimuli`` stimuli fire at
    #: ``min_firing`` or more (no desirable stimulus in range), the remembered goals react
    #: to these rules instead of ``longterm_rules`` (the seed, VI.C.1: the long-term list
    #: "keeps the ORG reacting ... when no desirable stimulus is within sensor range");
    #: empty: the same rules always. The default is the seed's distance-free rule, so a
    #: goal however far draws an idle ORG (the designer's rule reaches about 10 km at most)
    idle_longterm_rules: list[str] = [SEED_LONGTERM_RULE]
    #: an ORG with nothing worth reacting to recalls far water: while the best winner that
    #: is not a registered return fires below this, it is idle, and its dynamic goal is
    #: the water it remembers beyond T_virtual (its internal map) where a pass would find
    #: the most P_ND (:func:`org_agent.longterm.recall_goal`); 0: off (docs/notes-search.md
    #: section 35: random-64's and random-177's stalls)
    recall_below: float = Field(0.02, ge=0, le=1)
    #: claims on regions by nearness: a sensed cell that another sensed vessel lies nearer
    #: to than this one (the other's Voronoi cell) is that vessel's water first, and its
    #: PROB is scaled by this; 1: off (the seed). Two vessels that see one patch no longer
    #: both sail for it; the farther turns to water of its own (docs/notes-search.md 36)
    claim_nearer: float = Field(0.5, ge=0, le=1)
    #: ... and another vessel claims from where its course takes it too: the water nearer
    #: its position this many steps ahead (its last step repeated) than this vessel is
    #: claimed as well; 0: from where it is only (docs/notes-search.md section 36)
    claim_ahead_steps: int = Field(5, ge=0, le=50)
    #: in a fleet (more than one vessel), the attention focus is the top N water columns,
    #: each ranked by its best cell, not the top N cells. With 13 depth levels the seed's
    #: ten winners are often the depths of one column, one direction, and a fleet's
    #: vessel chases the fringe of its own cleared water in loops; over ten columns it
    #: heads down the middle of the unswept water. A vessel alone keeps the top N cells:
    #: their one direction is what lets it follow the edge of its cleared water round in
    #: a spiral, and ten columns break it (docs/notes-search.md section 40). False: the
    #: top N cells for every vessel (the seed)
    attend_columns: bool = True
    #: in a fleet, a vessel's dynamic goal (VI.C.1) is the water it claims: of the cells
    #: it remembers beyond T_physical that no other sensed vessel lies nearer to (its
    #: Voronoi cell, as the claims by nearness divide the water), the column whose
    #: T_physical box holds the most P_ND, and there the most probable cell
    #: (:func:`org_agent.longterm.claimed_goal`). The fleet divides the water left, and
    #: each vessel keeps a goal in its own share however far it lies; an idle vessel's
    #: recall still comes first. False: the far stimulus the instincts rank best (VI.C.1;
    #: docs/notes-search.md section 41)
    claimed_goal: bool = True
    #: instinct 4's aim, ``sir_reach``: the SE this share of geometries stays below at
    #: T_physical (the SE table over positions, bearings and target depths), floored at
    #: 0 dB. A sonar that still detects well at its reach (T_physical 3 km: +6.3 dB) aims
    #: there, so its passes abut; one whose SE falls below 0 inside its reach keeps 0 dB
    #: (docs/notes-search.md 37)
    sir_reach_quantile: float = Field(0.95, ge=0, le=1)
    #: a fleet's vessels aim at the reach too (``sir_reach_quantile``), and for them water
    #: already searched (PROB below 0.02) carries no signal excess, so it never ranks at
    #: the aim above far water another vessel claims. False: a fleet's vessels aim at 0 dB
    #: (docs/notes-search.md sections 37 and 42)
    fleet_reach_aim: bool = True
    #: with ``map+rules``: each new dynamic long-term goal (VI.C.1) is offered to the other
    #: vessels with the fresh rules, and they LEARN it into their long-term rows
    share_goals: bool = False
    #: static long-term goals: a human-defined pattern of waypoints (x, y, z), followed in
    #: order through the long-term rules; each is reached when the vessel passes within
    #: ``waypoint_radius_m``, then the next attracts; after the last the ORG reacts again.
    #: With a pattern, SEED_LONGTERM_RULE (no distance) joins the long-term rules, so a
    #: waypoint attracts however far it lies
    static_goals: list[tuple[float, float, float]] = []
    waypoint_radius_m: float = Field(1000.0, gt=0)


class SpeculationSpec(_Model):
    enabled: bool = True
    interval: int = Field(5, ge=1)
    alternates: int = Field(2, ge=1, le=16)
    #: steps per speculation; None = the steps to sail one sensor range,
    #: max(ceil(cell / step), ceil(T_physical / step)) (15 at paper-fig15)
    steps: int | None = Field(None, ge=1)
    #: an alternate is adopted only if its score beats the unchanged ORG's by this share
    #: (20 %: gains of 5-20 % over the horizon did not last, docs/notes-search.md)
    margin: float = Field(0.2, ge=0)
    #: ... and by this much P_ND (summed over cells) besides: three cells' worth, about
    #: what one step of the sonar's sweep clears (W x step / cell area is 2.4-4 cells in
    #: the bench's scenarios). Below it a win is noise of a vessel in searched water, and
    #: adopting it cost whole runs (docs/notes-search.md section 26; 0.05 before)
    margin_abs: float = Field(3.0, ge=0)
    param_experiments: bool = True
    #: experiments on the sonar depth (the seed's SNR_DEPTH, an internal parameter): an
    #: alternate sails with another of the table's sonar depths. With three kinds and two
    #: alternates the kinds take turns. On: 0.91-0.92 of speculation's t90 without it over
    #: 51 cases, behind the lawnmower in 10 of them, 16 before (docs/notes-search.md section 29)
    depth_experiments: bool = True
    new_rules: bool = True
    #: experiments that move one condition value of an existing rule (section VII.D)
    modify_rules: bool = False
    #: run alternates in worker processes (the agent service always does)
    processes: bool = False


class RunSpec(_Model):
    #: the horizon: the ORG's ITER property ranges over it, so stopping early is not the
    #: same as a shorter horizon (use the until_* fields for that)
    iterations: int = Field(150, ge=1, le=100000)
    seed: int = Field(0, ge=0)
    snapshot_interval: int = Field(25, ge=1)
    #: stop once the mean P_ND (whole area) is at most this (checked after every iteration,
    #: and before the first); summary.json then says ``"ended": "until_p"``
    until_p: float | None = Field(None, ge=0, le=1)
    #: stop after this many iterations without changing the horizon (``"ended": "until_iteration"``)
    until_iteration: int | None = Field(None, ge=0, le=100000)


class Scenario(_Model):
    name: str = "custom"
    description: str = ""
    grid: GridSpec = GridSpec()
    sonar: SonarSpec = SonarSpec()
    physics: PhysicsSpec = PhysicsSpec()
    sensing: SensingSpec = SensingSpec()
    org: OrgSpec = OrgSpec()
    speculation: SpeculationSpec = SpeculationSpec()
    run: RunSpec = RunSpec()
    vessels: list[VesselSpec] = [VesselSpec(id="v0")]

    @field_validator("vessels")
    @classmethod
    def _unique(cls, v):
        if not v:
            raise ValueError("at least one vessel is needed")
        ids = [x.id for x in v]
        if len(set(ids)) != len(ids):
            raise ValueError(f"vessel ids must be unique, got {ids}")
        return v

    @model_validator(mode="after")
    def _starts_inside(self):
        sx, sy, _ = self.grid.size_m
        for v in self.vessels:
            if v.start_m is not None and not (0 <= v.start_m[0] <= sx and 0 <= v.start_m[1] <= sy):
                raise ValueError(f"vessel {v.id} starts at {list(v.start_m)}, outside the {sx} x {sy} m area")
        return self

    @property
    def speculation_steps(self) -> int:
        if self.speculation.steps is not None:
            return self.speculation.steps
        step = self.physics.step_m
        return max(1, math.ceil(min(self.grid.cell_m) / step), math.ceil(self.sensing.t_physical_m / step))
