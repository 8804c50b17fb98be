"""The fast REACT / LEARN path (cached per-row plans, fused row-blocked Eq. 2 + Eq. 3,
sensed batches without the full matrices) against the reference functions
``fuzzy.membership`` / ``fuzzy.reaction`` on arrays stacked by hand from the row's
clusters, bit for bit; and the caches against learning between two decisions.

The reference runs its whole-batch products on one BLAS thread. With more threads
OpenBLAS splits a large product's rows between them, and where a split falls depends on
the machine (its cores and kernel), so a row may go through another micro-kernel and
round differently: the multi-threaded reference is not one set of bits. The fast path
keeps every product on one thread by its block sizes (fuzzy.block_size), so its bits are
the one-thread reference's on any machine (on a 2-core AMD EPYC the 3,077-row product
of test_react_bit_identical_with_many_rules differs in the last bit when threaded)."""

from types import SimpleNamespace

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from org_agent import fuzzy
from org_agent.factory import make_org
from org_agent.fuzzy import membership, reaction
from org_agent.memory import Core
from org_agent.properties import EXTERNAL, INTERNAL, LONGTERM, N_PROPS, REACTIVE, TRIANGULAR, P, PropertySpace
from org_agent.rules import parse_rule
from org_agent.sensing import STIMULUS_PROPS, SensedBatch, stimulus_batch
from org_agent.speculation import _random_rule
from org_agent.symbols import MemoryObject, PropertyObject
from schemas.scenario import Scenario
from world.world import World

RT = EXTERNAL | REACTIVE
IRT = INTERNAL | REACTIVE


def _space(triangular: bool = False) -> PropertySpace:
    sc = Scenario.model_validate({"sensing": {"t_physical_m": 6000.0, "t_virtual_m": 16000.0}})
    space = PropertySpace.from_scenario(sc, -40.0, 40.0)
    if triangular:  # a non-Gaussian column takes the element-wise path
        space.mf = space.mf.copy()
        space.mf[PropertySpace.cols(P.DTHETA)] = TRIANGULAR
    return space


def _core(space, rng, n_rules=10) -> Core:
    core = Core(space, max_rt=max(14, n_rules + 6), max_lt=8)
    inst = parse_rule("instinct3", space)
    inst.protected = True
    core.learn(inst, 0)
    core.learn(parse_rule("vessel: IF dist IS 0 THEN ddist IS large_pos", space, RT | 16), 0)
    cons = MemoryObject(PropertyObject(IRT).set(P.DPOS, [300.0, -200.0, 0.0]),
                        PropertyObject(IRT).set(P.DPOS, [250.0, -150.0, 0.0]), origin="constraint")
    core.learn(cons, 0)
    while sum(mo.effect is not None for mo in core.rows["rt"].items) < n_rules + 3:
        core.learn(_random_rule(space, rng), 0)
    # a remembered stimulus (condition only) and a rule using a property stimuli lack
    core.rows["rt"].items.append(MemoryObject(PropertyObject(RT).set(P.PROB, 0.5), None))
    core.rows["rt"].ids.append(999)
    core.rows["rt"].items.append(MemoryObject(PropertyObject(RT).set(P.PROB, 0.9).set(P.NUM_OBJECTS, 5.0),
                                              PropertyObject(RT).set(P.DNUM_OBJECTS, 0.5)))
    core.rows["rt"].ids.append(1000)
    core.rows["rt"].changed()
    return core


def _stimuli(space, rng, S, rxss=False, out_of_range=False):
    dist = rng.uniform(0.0, 16000.0, S)
    pos = np.column_stack([rng.uniform(0, 16000, S), rng.uniform(0, 16000, S), -rng.choice([30., 70., 110.], S)])
    prob = rng.uniform(0.0, 0.9, S)
    if out_of_range and S > 3:
        dist[1] = 17000.0  # beyond T_virtual: DIST out of its range
        prob[2] = -0.1
    rx = np.zeros(S, dtype=bool)
    if rxss and S > 2:  # false targets: a second group of rows (of one row, or more than SMALL)
        rx[rng.choice(S, size=1 if S < 1000 else S // 3 + 1, replace=False)] = True
    return SimpleNamespace(n=S, dist=dist, pos=pos, prob=prob, last_iter=rng.integers(0, 50, S),
                           dtheta=rng.uniform(0.0, 180.0, S), se=rng.uniform(-30.0, 30.0, S), rxss=rx)


def _by_hand(row):
    """The row's arrays stacked from its clusters (not the row's cache)."""
    C = PropertySpace.n_cols
    cv = np.array([mo.condition.values for mo in row.items], dtype=float).reshape(-1, C)
    ca = np.array([mo.condition.active for mo in row.items], dtype=bool).reshape(-1, N_PROPS)
    types = np.array([mo.condition.type for mo in row.items], dtype=int)
    ev = np.array([mo.effect.values if mo.effect is not None else np.zeros(C) for mo in row.items]).reshape(-1, C)
    ea = np.array([mo.effect.active if mo.effect is not None else np.zeros(N_PROPS, bool) for mo in row.items],
                  dtype=bool).reshape(-1, N_PROPS)
    return cv, ca, types, ev, ea


def _membership_1t(*args):
    """fuzzy.membership with its products on one BLAS thread (the module's docstring)."""
    with threadpool_limits(limits=1, user_api="blas"):
        return membership(*args)


def _reference_react(core, batch):
    row = core.row_for(batch.type)
    cv, ca, types, ev, ea = _by_hand(row)
    sel = np.flatnonzero(ea.any(axis=1) & (types == batch.type))  # Eq. 2 matches types only
    m = _membership_1t(core.space, batch.values, batch.active, batch.type, cv[sel], ca[sel], types[sel])
    with threadpool_limits(limits=1, user_api="blas"):
        cols, values, valid = reaction(core.space, m, ev[sel], ea[sel])
    indicator = m.max(axis=1) if m.shape[1] else np.zeros(batch.n)
    return cols, values, valid, indicator, m, [row.ids[j] for j in sel]


def _same(r, ref):
    cols, values, valid, indicator, m, ids = ref
    assert np.array_equal(r.cols, cols)
    assert r.values.shape == values.shape and r.values.tobytes() == values.tobytes()
    assert np.array_equal(r.valid, valid)
    assert r.indicator.tobytes() == indicator.tobytes()
    assert r.strengths.shape == m.shape and r.strengths.tobytes() == m.tobytes()
    assert r.cluster_ids == ids


@pytest.mark.parametrize("S", [1, 2, 5, fuzzy.SMALL, fuzzy.SMALL + 1, fuzzy.BLOCK, fuzzy.BLOCK + 1, fuzzy.BLOCK + 15,
                               2 * fuzzy.BLOCK + 7, 2 * fuzzy.BLOCK + 16])
@pytest.mark.parametrize("rxss", [False, True])
@pytest.mark.parametrize("triangular", [False, True])
def test_react_bit_identical_to_reference(S, rxss, triangular):
    rng = np.random.default_rng(S + 7 * rxss + 3 * triangular)
    space = _space(triangular)
    core = _core(space, rng)
    stim = _stimuli(space, rng, S, rxss=rxss, out_of_range=True)
    full = stimulus_batch(stim, 1.3)
    ref = _reference_react(core, full)
    assert ref[2].any()  # something reacts
    _same(core.react(SensedBatch(stim, 1.3)), ref)
    _same(core.react(full), ref)
    _same(core.react(SensedBatch(stim, 1.3)), ref)  # again, from the cached plans


@pytest.mark.parametrize("J", [1, 2, 3, 4, 5, 7])
@pytest.mark.parametrize("rxss", [False, True])
def test_the_indicator_is_each_row_s_largest_strength_for_every_number_of_rules(J, rxss):
    """The indicator takes the column-by-column path below four clusters with an effect
    and a transposed copy from four on; for each count, in the fused blocks (one group)
    and after memberships group by group (a second group, false targets), it is each
    row's largest m_j (numpy's max over the reference's memberships), bit for bit. With
    one cluster the reference gave other last bits until its stimulus matrix was made
    C-contiguous like the fast path's (a gather over columns came out in another layout,
    and the matrix-vector product summed in another order); the fast path was unchanged."""
    rng = np.random.default_rng(100 + J + 50 * rxss)
    space = _space()
    core = Core(space, max_rt=J + 2, max_lt=4)
    while sum(mo.effect is not None for mo in core.rows["rt"].items) < J:
        core.learn(_random_rule(space, rng), 0)
    assert sum(mo.effect is not None for mo in core.rows["rt"].items) == J
    stim = _stimuli(space, rng, 3 * fuzzy.SMALL + 5, rxss=rxss)
    ref = _reference_react(core, stimulus_batch(stim))
    r = core.react(SensedBatch(stim))
    _same(r, ref)
    assert r.strengths.shape[1] == J and np.count_nonzero(r.indicator) > fuzzy.SMALL
    assert r.indicator.tobytes() == np.max(ref[4], axis=1).tobytes()


def test_blocks_start_aligned_and_never_one_row():
    for B in (fuzzy.BLOCK, 512, 256):
        for S in (1, 2, B, B + 1, B + 15, B + 16, 5 * B + 3):
            bl = fuzzy.blocks(S, B)
            assert bl[0][0] == 0 and bl[-1][1] == S and all(a[1] == b[0] for a, b in zip(bl, bl[1:]))
            assert all(s % B == 0 for s, _ in bl)
            assert S == 1 or all(e - s > 1 for s, e in bl)
    assert fuzzy.block_size(13, 8) == fuzzy.BLOCK
    for n, k in ((13, 9), (16, 9), (30, 9), (60, 12)):  # each product stays on one OpenBLAS thread
        b = fuzzy.block_size(n, k)
        assert b % 256 == 0 and (b * n * k <= 262144 or b == 256)


def test_react_bit_identical_with_many_rules():
    """Enough rules that blocks shrink to keep each product on one thread."""
    rng = np.random.default_rng(21)
    space = _space()
    core = _core(space, rng, n_rules=24)
    core.rows["rt"].capacity = 40
    for S in (3 * 1024 + 5, 1024 + 1):
        stim = _stimuli(space, rng, S, out_of_range=True)
        assert fuzzy.block_size(len(core.rows["rt"].reaction_plan(space, RT)[1]), 8) < fuzzy.BLOCK
        _same(core.react(SensedBatch(stim)), _reference_react(core, stimulus_batch(stim)))


def test_memberships_bit_identical_to_reference():
    rng = np.random.default_rng(3)
    space = _space()
    core = _core(space, rng)
    row = core.rows["rt"]
    cv, ca, types, _, _ = _by_hand(row)
    for mo in [_random_rule(space, rng) for _ in range(5)] + [row.items[0], row.items[3]]:
        batch = mo.condition.as_batch()
        m, sel = core.memberships(batch, row, effect_only=False)
        ref = _membership_1t(space, batch.values, batch.active, batch.type, cv, ca, types)
        assert np.array_equal(sel, np.arange(len(row))) and m.tobytes() == ref.tobytes()
    # many-row batches through memberships() too, one group or two
    for S, rx in ((3000, False), (fuzzy.BLOCK + 1, True), (40, True)):
        stim = _stimuli(space, rng, S, rxss=rx, out_of_range=True)
        b = stimulus_batch(stim)
        m, _ = core.memberships(b, row, effect_only=False)
        assert m.tobytes() == _membership_1t(space, b.values, b.active, b.type, cv, ca, types).tobytes()


def test_react_cache_follows_learning():
    """Learn between two REACTs (create, merge, replace, an edit with changed(), a state
    load): each REACT equals the reference on the row's clusters as they are then, and
    a Core freshly loaded from the same state."""
    rng = np.random.default_rng(11)
    space = _space()
    core = _core(space, rng, n_rules=6)
    stim = _stimuli(space, rng, 2500)
    batch = stimulus_batch(stim)
    first = core.react(SensedBatch(stim))
    _same(first, _reference_react(core, batch))

    def check():
        r = core.react(SensedBatch(stim))
        _same(r, _reference_react(core, batch))
        fresh = Core(space, max_rt=14, max_lt=8)
        fresh.load_state(core.to_state())
        _same(fresh.react(SensedBatch(stim)), _reference_react(fresh, batch))
        _same(r, _reference_react(fresh, batch))
        return r

    new = _random_rule(space, rng)
    assert core.learn(new, 1)["event"] == "created"
    r = check()
    assert len(r.cluster_ids) == len(first.cluster_ids) + 1 and not np.array_equal(r.strengths[:, :-1].sum(), 0)

    near = MemoryObject(new.condition.copy(), PropertyObject(RT).set(P.DDIST, -0.9))
    assert core.learn(near, 2)["event"] == "merged"
    check()

    while len(core.rows["rt"]) < core.rows["rt"].capacity:
        core.learn(_random_rule(space, rng), 3)
    check()
    assert core.learn(_random_rule(space, rng), 4)["event"] == "replaced"
    check()

    row = core.rows["rt"]
    j = next(j for j, mo in enumerate(row.items) if mo.origin == "speculation")
    row.items[j].condition.values[PropertySpace.cols(P.PROB)] = 0.123  # an edit, as speculation's "modify"
    row.changed()
    check()

    core.load_state(core.to_state())
    check()


@pytest.mark.parametrize("triangular", [False, True])
def test_a_constraint_merged_keeps_the_stimuli_plan(triangular):
    """A constraint rule (another type) merged every iteration: REACT to stimuli holds
    only the clusters of the stimuli's type, so their membership plan is found again, not
    rebuilt, with Gaussian and with non-Gaussian columns, and REACT stays the reference's
    bit for bit (sign of zero included). A rule of the stimuli's own type learned:
    rebuilt, and still the reference's."""
    rng = np.random.default_rng(5)
    space = _space(triangular)
    core = _core(space, rng, n_rules=6)
    stim = _stimuli(space, rng, 900)
    batch = stimulus_batch(stim)
    row = core.rows["rt"]
    built = []
    orig = fuzzy.MembershipPlan.__init__

    def counting(self, sp, u_active, u_type, *a):
        built.append(int(u_type))
        orig(self, sp, u_active, u_type, *a)

    _same(core.react(SensedBatch(stim)), _reference_react(core, batch))
    fuzzy.MembershipPlan.__init__ = counting
    try:
        for k in range(3):
            cons = MemoryObject(PropertyObject(IRT).set(P.DPOS, [300.0 + 7 * k, -200.0, 0.0]),
                                PropertyObject(IRT).set(P.DPOS, [250.0 - 5 * k, -150.0, 0.0]), origin="constraint")
            kept = row.reaction_plan(space, RT)
            known = core.can_react(IRT)
            assert core.learn(cons, k + 1)["event"] == "merged"
            # the constraint rule is a rule before and after: REACT's slots for stimuli stay
            assert row.reaction_plan(space, RT) is kept and known
            assert "types" in row._eplans and "sel" in row._eplans
            _same(core.react(SensedBatch(stim)), _reference_react(core, batch))
            cplan = row.reaction_plan(space, IRT)[0]
            assert np.array_equal(cplan.E[:, :2], np.array([[m.effect.values[c] for c in cplan.cols[:2]]
                                                            for m in row.items if m.condition.type == IRT]))
        assert built.count(RT) == 0
        # a new constraint rule (far from the merged one) in a new last slot: the
        # stimuli's plan and slots stay too
        kept = row.reaction_plan(space, RT)
        far = MemoryObject(PropertyObject(IRT).set(P.DPOS, [-3000.0, 2500.0, 0.0]),
                           PropertyObject(IRT).set(P.DPOS, [-2500.0, 2000.0, 0.0]), origin="constraint")
        assert core.learn(far, 8)["event"] == "created"
        assert row.reaction_plan(space, RT) is kept
        _same(core.react(SensedBatch(stim)), _reference_react(core, batch))
        built.clear()
        assert core.learn(_random_rule(space, rng), 9)["event"] in ("created", "replaced")
        _same(core.react(SensedBatch(stim)), _reference_react(core, batch))
        assert built.count(RT) >= 1
    finally:
        fuzzy.MembershipPlan.__init__ = orig
    assert any(mo.origin == "constraint" and mo.merge_count >= 3 for mo in row.items)


def test_longterm_goal_refresh_is_seen():
    """Goals are refreshed in place every iteration (then row.changed()); REACT of the
    goals must see the new values although the rules' plans are kept."""
    space = _space()
    core = Core(space, max_rt=10, max_lt=8)
    core.learn(parse_rule("IF prob IS large_pos THEN ddist IS large_neg INTENT dprob IS large_neg", space,
                          EXTERNAL | LONGTERM), 0)
    goal = MemoryObject(PropertyObject(EXTERNAL | LONGTERM).set(P.POS, [1000.0, 2000.0, -30.0])
                        .set(P.PROB, 0.9).set(P.DIST, 4000.0), None, origin="goal")
    core.learn(goal, 0)
    row = core.rows["lt"]
    for prob in (0.9, 0.2, 0.6):
        row.items[1].condition.values[PropertySpace.cols(P.PROB)] = prob
        row.changed()
        b = row.items[1].condition.as_batch()
        _same(core.react(b), _reference_react(core, b))


def _one_vessel(name: str) -> Scenario:
    """paper-fig15's geometry, one vessel at its start: the decisions' test bed."""
    return Scenario.model_validate({
        "name": name, "grid": {"size_m": [16000.0, 16000.0, 195.0]},
        "sensing": {"t_physical_m": 6000.0, "t_virtual_m": 16000.0},
        "vessels": [{"id": "v0", "start_m": [8000.0, 800.0, 0.0], "heading_deg": 90.0}]})


def test_decision_after_learning_equals_fresh_org():
    """An ORG that decided, learned a rule and decides again gives the decision an ORG
    built fresh from its state gives (nothing cached survives the change)."""
    sc = _one_vessel("fast-cache")
    world = World(sc)
    org = make_org(sc, world, "v0")
    rng = np.random.default_rng(5)
    stim = world.sense("v0")
    org.decide(stim)
    for k in range(4):
        mo = _random_rule(org.space, rng)
        mo.condition = PropertyObject(RT).set(P.PROB, 0.6 + 0.1 * k).set(P.DIST, 5000.0 + 500 * k)
        org.core.learn(mo, 1)
        state = org.to_state()
        d = org.decide(stim)
        fresh = make_org(sc, world, "v0")
        fresh.load_state(state)
        e = fresh.decide(stim)
        assert d.move == e.move and d.rule_ids == e.rule_ids
        assert d.winners.tobytes() == e.winners.tobytes()
        assert d.winner_indicator.tobytes() == e.winner_indicator.tobytes()
        assert d.winner_strengths.tobytes() == e.winner_strengths.tobytes()


@pytest.mark.parametrize("returns", ["none", "some", "all"])
def test_sensed_batch_is_stimulus_batch(returns):
    """The same values, active sets, rows (with their type) and groups as stimulus_batch,
    with no stimulus, some or every one a registered return (one group, two, one), with
    and without the area (EDGE)."""
    rng = np.random.default_rng(2)
    space = _space()
    stim = _stimuli(space, rng, 300, rxss=returns == "some")
    if returns == "all":
        stim.rxss = np.ones(300, dtype=bool)
    for area in (None, (0.0, 0.0, 16000.0, 12000.0)):
        for scale in (1.0, 1 / 0.7):
            a, b = SensedBatch(stim, scale, area), stimulus_batch(stim, scale, area)
            assert np.array_equal(a.values, b.values) and np.array_equal(a.active, b.active)
            assert a.active.dtype == bool
            assert np.array_equal(a.take(np.arange(PropertySpace.n_cols)), b.values)
            for i in (0, 17, 299) + tuple(int(j) for j in np.flatnonzero(stim.rxss)[:1]):
                ra, rb = a.row(i), b.row(i)
                assert ra.values.tobytes() == rb.values.tobytes() and np.array_equal(ra.active, rb.active)
                assert ra.type == rb.type == a.type
                # a row is the caller's own object (the groups' active sets are shared, read-only)
                ra.set(P.NUM_OBJECTS, 4.0)
                assert ra.active[P.NUM_OBJECTS] and not a.row(i).active[P.NUM_OBJECTS]
            groups_a = [(None if r is None else list(r), list(act)) for r, act in a.groups()]
            groups_b = [(None if r is None else list(r), list(act)) for r, act in b.groups()]
            assert groups_a == groups_b and len(groups_a) == (2 if returns == "some" else 1)
            assert all(act.dtype == bool and not act.flags.writeable for _, act in a.groups())
            rx = bool(stim.rxss[0])
            assert groups_a[0][1][P.RXSS] == rx and groups_a[0][1][P.EDGE] == (area is not None)
    assert set(STIMULUS_PROPS) <= set(np.flatnonzero(a.active[0]))


def test_sensed_bounds_ignore_nan_and_a_row_subset_is_its_own():
    """bounds(cols[, rows]): the per-column minima and maxima of take(cols, rows), NaN
    ignored; the bounds of a subset of rows are not those of the whole (nor cached as
    them), and the whole's after a subset's are the whole's."""
    rng = np.random.default_rng(5)
    space = _space()
    stim = _stimuli(space, rng, 50)
    stim.se[[3, 9]] = [np.nan, 45.0]
    stim.dist[0] = np.nan
    a = SensedBatch(stim, 1.0)
    cols = np.array([PropertySpace.cols(P.SIR).start, PropertySpace.cols(P.DIST).start])
    rows = np.arange(10, 30)
    lo, hi = a.bounds(cols, rows)
    assert lo.tolist() == [stim.se[rows].min(), stim.dist[rows].min()]
    assert hi.tolist() == [stim.se[rows].max(), stim.dist[rows].max()]
    for _ in range(2):  # computed, then from the cache
        lo, hi = a.bounds(cols)
        assert lo.tolist() == [np.nanmin(stim.se), np.nanmin(stim.dist)]
        assert hi.tolist() == [45.0, np.nanmax(stim.dist)]
    lo, hi = a.bounds(cols, rows)  # a subset after the whole: the subset's again
    assert lo.tolist() == [stim.se[rows].min(), stim.dist[rows].min()]
    _, mlo, mhi = a.matrix(cols)  # the matrix's bounds: the same, per column
    assert mlo.tolist() == [np.nanmin(stim.se), np.nanmin(stim.dist)]
    assert mhi.tolist() == [45.0, np.nanmax(stim.dist)]
    clean = SensedBatch(_stimuli(space, np.random.default_rng(6), 50), 1.0)  # no NaN: the first reduction
    U, mlo, mhi = clean.matrix(cols)
    assert mlo.tolist() == U.min(axis=0).tolist() and mhi.tolist() == U.max(axis=0).tolist()
    assert mlo[0] != mlo[1] and mhi[0] != mhi[1]


@pytest.mark.parametrize("case", ["in_range", "out_of_range", "nan"])
def test_single_block_react(case):
    """A batch of one block (the decision's usual size): the same reaction as the
    reference, in range, out of range and with a NaN."""
    rng = np.random.default_rng(11)
    space = _space()
    core = _core(space, rng)
    stim = _stimuli(space, rng, 1000, out_of_range=case == "out_of_range")
    if case == "nan":
        stim.se[5] = np.nan
    sb = SensedBatch(stim, 1.0)
    ref = _reference_react(core, stim_full := stimulus_batch(stim, 1.0))
    if case == "nan":  # NaN rows: NaN either way (its sign bit differed before as well)
        r = core.react(sb)
        for got, want in zip((r.values, r.valid, r.indicator, r.strengths), (ref[1], ref[2], ref[3], ref[4])):
            np.testing.assert_array_equal(got, want)
        return
    _same(core.react(sb), ref)
    _same(core.react(stim_full), ref)


def _lt_core(space):
    core = Core(space, max_rt=10, max_lt=4)
    core.learn(parse_rule("IF prob IS large_pos THEN ddist IS large_neg INTENT dprob IS large_neg", space,
                          EXTERNAL | LONGTERM), 0)
    return core


def _goal(x, prob=0.9):
    return MemoryObject(PropertyObject(EXTERNAL | LONGTERM).set(P.POS, [x, 2000.0, -30.0])
                        .set(P.PROB, prob).set(P.DIST, 4000.0), None, origin="goal")


def test_goal_changes_keep_the_rule_plans():
    """Goals (no effect) created, merged, replaced or refreshed leave the long-term rules'
    plans (same objects) and REACT stays the reference's."""
    space = _space()
    core = _lt_core(space)
    row = core.rows["lt"]
    b = _goal(1000.0).condition.as_batch()
    core.react(b)
    plans = dict(row._eplans)
    assert plans
    core.learn(_goal(1000.0), 1)  # created
    core.learn(_goal(1000.0, 0.85), 2)  # merged
    for x in (5000.0, 9000.0, 13000.0):  # the row fills, then a goal replaces a goal
        core.learn(_goal(x, 0.3), 3)
    assert core.history[-1]["event"] == "replaced"
    row.items[1].condition.values[PropertySpace.cols(P.PROB)] = 0.4
    row.changed(effects=False)
    assert all(row._eplans[k] is v for k, v in plans.items() if k in row._eplans)
    key = ("r", id(space), b.type)
    assert key in row._eplans and row._eplans[key] is plans[key]
    goals = [j for j, mo in enumerate(row.items) if mo.effect is None]
    batch = row.items[goals[0]].condition.as_batch()
    _same(core.react(batch), _reference_react(core, batch))


def test_rule_changes_drop_the_rule_plans():
    """A rule learned, merged into a rule, replacing a goal, edited in place (then
    changed()), adopted (load_state) or shared: the plans and effect types follow."""
    space = _space()
    core = _lt_core(space)
    row = core.rows["lt"]
    b = _goal(1000.0).condition.as_batch()

    def check():
        _same(core.react(b), _reference_react(core, b))

    check()
    for x in (1000.0, 5000.0, 9000.0):
        core.learn(_goal(x), 1)
    check()
    rule = parse_rule("IF dist IS small_pos THEN ddist IS large_pos", space, EXTERNAL | LONGTERM)
    ev = core.learn(rule, 2)  # the row is full: the rule replaces a goal
    assert ev["event"] == "replaced"
    check()
    assert core.learn(parse_rule("IF dist IS small_pos THEN ddist IS medium_pos", space, EXTERNAL | LONGTERM),
                      3)["event"] == "merged"
    check()
    j = next(j for j, mo in enumerate(row.items) if mo.effect is not None)
    row.items[j].effect.values[PropertySpace.cols(P.DDIST)] = 0.25
    row.changed()
    check()
    core.load_state(core.to_state())
    row = core.rows["lt"]
    check()


def test_can_react_follows_the_rule_base():
    """can_react (which lets self-reflection and the internal long-term REACT be skipped)
    follows learning, replacement, adoption and shared rules."""
    space = _space()
    core = Core(space, max_rt=3, max_lt=4)
    assert not core.can_react(IRT) and not core.can_react(INTERNAL | LONGTERM)
    core.learn(MemoryObject(PropertyObject(IRT).set(P.DPOS, [1.0, 2.0, 0.0]), None), 0)  # no effect
    assert not core.can_react(IRT)
    cons = MemoryObject(PropertyObject(IRT).set(P.DPOS, [300.0, -200.0, 0.0]),
                        PropertyObject(IRT).set(P.DPOS, [250.0, -150.0, 0.0]), origin="constraint")
    core.learn(cons, 1)
    assert core.can_react(IRT) and not core.can_react(RT)
    state = core.to_state()
    fresh = Core(space, max_rt=3, max_lt=4)
    assert not fresh.can_react(IRT)
    fresh.load_state(state)  # adoption
    assert fresh.can_react(IRT)
    while len(core.rows["rt"]) < core.rows["rt"].capacity:
        core.learn(_random_rule(space, np.random.default_rng(len(core.rows["rt"]))), 2)
    assert core.can_react(RT)


def test_self_reflection_skip_is_the_same_decision():
    """With and without constraint rules, the decision equals the one of an ORG built
    fresh from the same state (whose caches are empty), and a shared rule is seen."""
    sc = _one_vessel("fast-skip")
    world = World(sc)
    org = make_org(sc, world, "v0")
    stim = world.sense("v0")
    org.decide(stim)
    from org_agent.memory import _mo_to_state
    cons = MemoryObject(PropertyObject(IRT).set(P.DPOS, [0.0, 0.0, 0.0]),
                        PropertyObject(IRT).set(P.DPOS, [-150.0, 40.0, 0.0]), origin="constraint")
    shared = _random_rule(org.space, np.random.default_rng(3))
    for step in ("none", "constraint", "shared"):
        if step == "constraint":
            org.core.learn(cons, 1)
        elif step == "shared":
            org.learn_shared([_mo_to_state(shared)], "v1", 2)
        state = org.to_state()
        d = org.decide(stim)
        fresh = make_org(sc, world, "v0")
        fresh.load_state(state)
        e = fresh.decide(stim)
        assert d.move == e.move and d.requested == e.requested and d.predicted_change == e.predicted_change
        assert d.rule_ids == e.rule_ids and d.winner_strengths.tobytes() == e.winner_strengths.tobytes()
        if step != "none":
            assert org.core.can_react(IRT)


@pytest.mark.parametrize("S", [5, fuzzy.BLOCK + 1])
def test_react_over_its_type_equals_react_over_every_rule(S):
    """REACT holds only the clusters of the input's type: over every cluster with an
    effect (Eq. 2 and Eq. 3 as fuzzy.membership and fuzzy.reaction define them) the
    others' memberships are 0 and the reaction and indicator are the same numbers."""
    rng = np.random.default_rng(40 + S)
    space = _space()
    core = _core(space, rng)
    row = core.rows["rt"]
    cv, ca, types, ev, ea = _by_hand(row)
    assert len(set(types[ea.any(axis=1)])) >= 3  # stimuli's rules, a vessel rule, a constraint rule
    stim = _stimuli(space, rng, S)
    batch = stimulus_batch(stim)
    every = np.flatnonzero(ea.any(axis=1))
    m_all = _membership_1t(space, batch.values, batch.active, batch.type, cv[every], ca[every], types[every])
    cols_all, values_all, valid_all = reaction(space, m_all, ev[every], ea[every])
    r = core.react(SensedBatch(stim))
    own = types[every] == batch.type
    assert r.cluster_ids == [row.ids[j] for j in every[own]]
    assert not m_all[:, ~own].any() and np.allclose(r.strengths, m_all[:, own], rtol=0, atol=1e-15)
    assert np.allclose(r.indicator, m_all.max(axis=1), rtol=0, atol=1e-15)
    for k, c in enumerate(cols_all):
        hit = np.flatnonzero(r.cols == c)
        if hit.size:
            assert np.array_equal(r.valid[:, hit[0]], valid_all[:, k])
            assert np.allclose(r.values[:, hit[0]], values_all[:, k], rtol=1e-12, atol=1e-9)
        else:  # a column only other types' rules have: nothing of this type reacts there
            assert not valid_all[:, k].any()
    assert valid_all.any()


@pytest.mark.parametrize("triangular", [False, True])
def test_a_merge_builds_the_next_plan_on_the_same_structure(triangular):
    """LEARN of a constraint merged every iteration (its values move, the row's active sets
    and types stay): each memberships call over the whole row builds a new plan, as the
    content changed, but on the PlanStructure of the first (no new one), and gives the
    reference's bits; LEARN itself compares through REACT's plan, patched (none built); a
    rule of another active set learned: a new structure, still the reference's bits."""
    rng = np.random.default_rng(11)
    space = _space(triangular)
    core = _core(space, rng, n_rules=6)
    row = core.rows["rt"]
    built, structures = [], []
    orig_plan, orig_struct = fuzzy.MembershipPlan.__init__, fuzzy.PlanStructure.__init__

    def plan(self, *a, **k):
        built.append(1)
        orig_plan(self, *a, **k)

    def struct(self, *a, **k):
        structures.append(1)
        orig_struct(self, *a, **k)

    def check(mo):
        batch = mo.condition.as_batch()
        m, _ = core.memberships(batch, row, effect_only=False)
        cv, ca, types, _, _ = _by_hand(row)
        assert m.tobytes() == _membership_1t(space, batch.values, batch.active, batch.type, cv, ca, types).tobytes()

    def cons(k):
        return MemoryObject(PropertyObject(IRT).set(P.DPOS, [300.0 + 11 * k, -200.0 + 3 * k, 0.0]),
                            PropertyObject(IRT).set(P.DPOS, [250.0 - 5 * k, -150.0, 0.0]), origin="constraint")

    check(cons(0))
    core.react(cons(0).condition.as_batch())  # self-reflection's REACT: the constraint rules' plan
    fuzzy.MembershipPlan.__init__, fuzzy.PlanStructure.__init__ = plan, struct
    try:
        for k in range(1, 4):
            assert core.learn(cons(k), k)["event"] == "merged"  # the values of one cluster move
            check(cons(k + 1))
        assert len(built) == 3 and structures == []  # check's three; LEARN's plan was patched
        rule = _random_rule(space, rng)
        assert core.learn(rule, 9)["event"] in ("created", "replaced")  # a new active set in the row
        structures.clear()
        check(cons(5))
        assert structures == [1]
    finally:
        fuzzy.MembershipPlan.__init__, fuzzy.PlanStructure.__init__ = orig_plan, orig_struct


def test_learn_compares_a_rule_through_react_s_plan():
    """LEARN of a rule needs its memberships to the rules of its type only (it merges a
    rule into a rule, and Eq. 2 gives 0 to other types): through REACT's plan they are the
    whole row's reference bits, 0 elsewhere. Where a cluster of that type has no effect
    (a remembered stimulus) REACT's plan does not cover the type, and LEARN takes the
    whole row's memberships; so does the listing's variant."""
    rng = np.random.default_rng(17)
    space = _space()
    core = _core(space, rng, n_rules=6)
    row = core.rows["rt"]
    cv, ca, types, ev, ea = _by_hand(row)
    has = ea.any(axis=1)
    cons = MemoryObject(PropertyObject(IRT).set(P.DPOS, [310.0, -190.0, 0.0]),
                        PropertyObject(IRT).set(P.DPOS, [240.0, -150.0, 0.0]), origin="constraint")
    b = cons.condition.as_batch()
    ref = _membership_1t(space, b.values, b.active, IRT, cv, ca, types)[0]
    m = core._rule_memberships(cons, row)
    assert m.shape == (1, len(row)) and (m[0] > 0.5).sum() == 1  # the constraint rule, close by
    assert m[0].tobytes() == np.where(has, ref, 0.0).tobytes()
    assert core._rule_memberships(_random_rule(space, rng), row) is None  # RT has a remembered stimulus
    core.variant = "listing"
    assert core._rule_memberships(cons, row) is None


@pytest.mark.parametrize("triangular", [False, True])
def test_a_rule_merged_on_its_properties_patches_react_s_plans(triangular):
    """A rule merged into a rule on the properties it has (its values move; its active
    sets and type stay): REACT's plans for its type are patched, none is built (neither
    a MembershipPlan nor a ReactionPlan), and REACT stays the reference's bit for bit:
    the constraint rules for self-reflection's one input, the external rules for 900
    stimuli (a triangular DTHETA takes the element-wise path). A merge that adds a
    property to the rule builds them anew."""
    rng = np.random.default_rng(23)
    space = _space(triangular)
    core = _core(space, rng, n_rules=6)
    row = core.rows["rt"]
    rule = parse_rule("IF prob IS 0.37 AND dtheta IS 61 THEN ddist IS 0.23", space)
    core.learn(rule, 1)
    slot = len(row) - 1 if row.items[-1].condition is rule.condition else None
    assert slot is not None
    stim = _stimuli(space, rng, 900)
    batch = stimulus_batch(stim)
    one = PropertyObject(IRT).set(P.DPOS, [330.0, -190.0, 0.0]).as_batch()
    built = []
    orig_m, orig_r = fuzzy.MembershipPlan.__init__, fuzzy.ReactionPlan.__init__

    def m_init(self, *a, **k):
        built.append("m")
        orig_m(self, *a, **k)

    def r_init(self, *a, **k):
        built.append("r")
        orig_r(self, *a, **k)

    def all_same():
        _same(core.react(SensedBatch(stim)), _reference_react(core, batch))
        _same(core.react(one), _reference_react(core, one))

    def layouts():  # the memory order of each plan's arrays (C and F contiguity), by key
        out = {}
        for key, v in row._eplans.items():
            for p in (v if isinstance(v, tuple) else (v,)):
                arrays = ((p.E,) if isinstance(p, fuzzy.ReactionPlan) else
                          (p.V, p.A, p.AV, p.AV2, p.c) if isinstance(p, fuzzy.MembershipPlan) and p.live else ())
                if arrays:
                    out[key] = tuple((a.flags.c_contiguous, a.flags.f_contiguous) for a in arrays)
        return out

    # an internal input that shares no property with the constraint rules: a plan that is
    # not live, which a patch must leave as it is
    unrelated = PropertyObject(IRT).set(P.DTHETA, 12.0).as_batch()
    all_same()
    _same(core.react(unrelated), _reference_react(core, unrelated))
    assert any(isinstance(p, fuzzy.MembershipPlan) and not p.live for p in row._eplans.values())
    built_layouts = layouts()
    fuzzy.MembershipPlan.__init__, fuzzy.ReactionPlan.__init__ = m_init, r_init
    try:
        for k in range(3):
            cons = MemoryObject(PropertyObject(IRT).set(P.DPOS, [300.0 + 13 * k, -200.0, 0.0]),
                                PropertyObject(IRT).set(P.DPOS, [250.0 - 7 * k, -150.0, 0.0]), origin="constraint")
            assert core._rule_memberships(cons, row) is not None
            assert core.learn(cons, k + 2)["event"] == "merged"
            assert built == []  # compared through REACT's plan, which was patched
            # the stacked arrays are patched too, not dropped, and hold the merged values
            assert row._cache is not None
            for got, want in zip(row._cache, _by_hand(row)):
                assert got.tobytes() == want.tobytes()
            # a patched plan is as read-only as a built one (plans are shared by content)
            plans = [p for v in row._eplans.values() for p in (v if isinstance(v, tuple) else (v,))
                     if isinstance(p, fuzzy.ReactionPlan) or isinstance(p, fuzzy.MembershipPlan) and p.live]
            assert {type(p) for p in plans} == {fuzzy.MembershipPlan, fuzzy.ReactionPlan}
            for p in plans:
                arrays = (p.E,) if isinstance(p, fuzzy.ReactionPlan) else (p.V, p.A, p.AV, p.AV2, p.c)
                arrays += () if isinstance(p, fuzzy.ReactionPlan) or p.all_gauss else (p.o_V,)
                assert not any(a.flags.writeable for a in arrays)
            near = parse_rule(f"IF prob IS {0.38 + 0.01 * k:.2f} AND dtheta IS {62 + k} THEN ddist IS 0.25", space)
            ev = core.learn(near, k + 2)  # compared with the whole row (a remembered stimulus has RT)
            assert ev["event"] == "merged" and ev["slot"] == slot
            built.clear()
            all_same()
            _same(core.react(unrelated), _reference_react(core, unrelated))
            assert built == []
            # patched in the layout of the plans built anew (a C-ordered copy of the F-ordered
            # values would send the products to another BLAS kernel, with other rounding)
            now = layouts()
            assert sum(len(set(now[key][0])) > 1 for key in now.keys() & built_layouts.keys()) >= 2  # one order
            assert all(now[key] == built_layouts[key] for key in now.keys() & built_layouts.keys())
        wider = parse_rule("IF prob IS 0.4 AND dtheta IS 64 THEN ddist IS 0.25 AND dnum_objects IS 0.1", space)
        assert core.can_react(IRT)
        cons_plan = row.reaction_plan(space, IRT)
        assert core.learn(wider, 9)["slot"] == slot  # merged, with a property the rule lacked
        # ... which drops the plans of its type only, and keeps the rules' slots
        assert row.reaction_plan(space, IRT) is cons_plan
        assert "sel" in row._eplans and "types" in row._eplans
        all_same()
        assert "m" in built and "r" in built
    finally:
        fuzzy.MembershipPlan.__init__, fuzzy.ReactionPlan.__init__ = orig_m, orig_r


# -- the plans' pieces by hand (surviving mutants of org_agent/fuzzy.py, stop 29) ---------

def test_blocks_and_their_longest_by_hand():
    """blocks(): multiples of B, a last block shorter than 16 rows joins the one before it
    (one of exactly 16 stays); block_rows(): the longest of them, 0 for no input."""
    B = 256
    assert fuzzy.blocks(5 * B + 3, B) == [(0, 256), (256, 512), (512, 768), (768, 1024), (1024, 1283)]
    assert fuzzy.blocks(2 * B + 15, B) == [(0, 256), (256, 527)]
    assert fuzzy.blocks(2 * B + 16, B) == [(0, 256), (256, 512), (512, 528)]
    assert fuzzy.blocks(0, B) == []
    assert fuzzy.block_rows(0, B) == 0
    assert fuzzy.block_rows(600, B) == 256  # (0, 256), (256, 512), (512, 600)
    assert fuzzy.block_rows(2 * B + 15, B) == 271
    assert fuzzy.block_rows(5 * B + 3, B) == 259


def test_block_size_halves_to_256_and_keeps_a_product_of_exactly_one_thread():
    """b n k at most 262,144 stays on one OpenBLAS thread: 2048 x 128 x 1 is exactly that
    (not halved); 2048 x 129 is over (1024); the halving stops at 256 however large."""
    assert fuzzy.block_size(128, 1) == 2048
    assert fuzzy.block_size(129, 1) == 1024
    assert fuzzy.block_size(1000, 12) == 256
    assert fuzzy.block_size(64, 8) == 512  # 512 x 64 x 8 = 262,144


def test_column_bounds_ignore_nan_column_by_column():
    U = np.array([[1.0, np.nan, 5.0], [-2.0, 3.0, np.nan], [0.5, 4.0, 7.0]])
    lo, hi = fuzzy.column_bounds(U)
    assert lo.tolist() == [-2.0, 3.0, 5.0] and hi.tolist() == [1.0, 4.0, 7.0]


def _two_cluster_plan(space, structure=False):
    """A plan of two clusters: PROB 0.01 / DIST 3700 m, and PROB 0.5 alone (RT)."""
    a = PropertyObject(RT).set(P.PROB, 0.01).set(P.DIST, 3700.0)
    b = PropertyObject(RT).set(P.PROB, 0.5)
    va, aa, ty = np.array([a.values, b.values]), np.array([a.active, b.active]), np.array([RT, RT])
    st = fuzzy.PlanStructure(space, a.active, RT, aa, ty) if structure else None
    return fuzzy.MembershipPlan(space, a.active, RT, va, aa, ty, st), a, (va, aa, ty)


def test_a_plan_built_alone_is_the_reference_and_clamps_log_m_at_zero():
    """A plan built without a given structure (it makes its own) gives the reference's
    bits and the numbers by hand. An input at the first cluster's centre has membership
    1 exactly: PROB 0.01 and DIST 3700 m are values for which the expanded form
    (2U)(AV) - (UU)A - c rounds to +2.2e-16 here, for one row and for a block of 70,
    which exp would make 1.0000000000000002;
    Eq. 2's m is at most 1, so log m is clamped at 0. To the PROB-only cluster (M = 1,
    N = 1): exp(-5 (0.49 / 0.5)^2) = exp(-4.802)."""
    space = _space()
    plan, a, (va, aa, ty) = _two_cluster_plan(space)
    built, _, _ = _two_cluster_plan(space, structure=True)
    U = np.array([a.values, PropertyObject(RT).set(P.PROB, 0.3).set(P.DIST, 8000.0).values])
    m = plan.membership(U[:, plan.cols])
    ref = _membership_1t(space, U, a.active, RT, va, aa, ty)
    assert m.tobytes() == ref.tobytes() == built.membership(U[:, built.cols]).tobytes()
    assert m[0, 0] == 1.0  # not 1.0000000000000002
    assert plan.membership(U[:1, plan.cols])[0, 0] == 1.0  # one row alone
    assert m[0, 1] == pytest.approx(np.exp(-5.0 * (0.49 / 0.5) ** 2), rel=1e-12)
    # PROB 0.3, DIST 8000 to cluster a: r = (0.99, 12300); exp(-(5 (0.29/0.99)^2 + 20 (4300/12300)^2))
    assert m[1, 0] == pytest.approx(np.exp(-(5 * (0.29 / 0.99) ** 2 + 20 * (4300 / 12300) ** 2)), rel=1e-12)
    # the same input in a block of rows (m_block's clamp), more rows than SMALL
    many = np.repeat(U[:1, plan.cols], fuzzy.SMALL + 5, axis=0)
    assert (plan.membership(many)[:, 0] == 1.0).all()


def test_a_plan_with_nothing_to_match_or_no_input_gives_zeros_of_its_shape():
    space = _space()
    plan, a, _ = _two_cluster_plan(space)
    assert plan.membership(np.zeros((0, len(plan.cols)))).shape == (0, 2)
    internal = PropertyObject(IRT).set(P.DPOS, [1.0, 2.0, 0.0])  # another type: no cluster can match
    dead = fuzzy.MembershipPlan(space, internal.active, IRT, np.array([a.values]), np.array([a.active]),
                                np.array([RT]))
    assert not dead.live
    z = dead.membership(np.ones((3, 2)))
    assert z.shape == (3, 1) and not z.any()


def test_a_plan_over_many_rows_with_a_merged_tail_is_the_reference():
    """More rows than a block, the last few joining the block before it: the workspace
    holds the longest block, and every row is the reference's."""
    space = _space()
    plan, a, (va, aa, ty) = _two_cluster_plan(space)
    bs = fuzzy.block_size(plan.J, len(plan.cols))
    rng = np.random.default_rng(3)
    S = 2 * bs + 5
    U = np.tile(a.values, (S, 1))
    U[:, PropertySpace.cols(P.PROB).start] = rng.uniform(0.0, 1.0, S)
    U[:, PropertySpace.cols(P.DIST).start] = rng.uniform(0.0, 16000.0, S)
    assert fuzzy.block_rows(S, bs) == bs + 5
    m = plan.membership(U[:, plan.cols])
    assert m.tobytes() == _membership_1t(space, U, a.active, RT, va, aa, ty).tobytes()


def test_a_plan_s_structure_tiles_and_index_are_kept_and_read_only():
    """What a plan shares between calls and versions is read-only: the structure's
    arrays, the tiles of c and p alive (kept for the block size until another is asked);
    scratch is new on every call. all_gauss tells the Gaussian-only plan from one with a
    triangular column. A reaction plan indexes its effect columns by position."""
    space = _space()
    plan, _, _ = _two_cluster_plan(space)
    st = plan.structure
    assert st.all_gauss is True
    for arr in (st.cols, st.W, st.lo, st.hi, st.gcols, st.sigma, st.pa):
        assert not arr.flags.writeable
    ws1, ws2 = plan.workspace(300, 2), plan.workspace(300, 2)
    assert ws1["c"] is ws2["c"] and ws1["pa"] is ws2["pa"] and ws1["U"] is not ws2["U"]
    assert not ws1["c"].flags.writeable and not ws1["pa"].flags.writeable
    assert ws1["c"].shape == (300, 2) and (ws1["c"] == plan.c).all()
    assert plan.workspace(128, 2)["c"] is not ws1["c"]
    tri = _space(triangular=True)
    t = PropertyObject(RT).set(P.DTHETA, 40.0).set(P.PROB, 0.2)
    assert fuzzy.PlanStructure(tri, t.active, RT, t.active[None], np.array([RT])).all_gauss is False
    e = PropertyObject(RT).set(P.DDIST, 0.5).set(P.DPROB, -0.2)
    rp = fuzzy.ReactionPlan(space, e.values[None], e.active[None])
    assert rp.index == {int(c): k for k, c in enumerate(rp.cols)}
    assert sorted(rp.index) == sorted(int(c) for p in (P.DDIST, P.DPROB)
                                      for c in range(PropertySpace.cols(p).start, PropertySpace.cols(p).stop))


# -- the row's caches (surviving mutants of org_agent/memory.py, stop 29) -----------------

def _cons(dx, dy):
    return MemoryObject(PropertyObject(IRT).set(P.DPOS, [dx, dy, 0.0]),
                        PropertyObject(IRT).set(P.DPOS, [dx * 0.8, dy * 0.8, 0.0]), origin="constraint")


def test_plans_are_read_only_as_built():
    """Plans are shared by content between a row's versions: every array of a membership
    or reaction plan the row built is read-only."""
    rng = np.random.default_rng(8)
    space = _space()
    core = _core(space, rng, n_rules=4)
    core.react(SensedBatch(_stimuli(space, rng, 300)))
    core.react(PropertyObject(IRT).set(P.DPOS, [100.0, 50.0, 0.0]).as_batch())
    plans = [v for k, v in core.rows["rt"]._eplans.items() if isinstance(k, tuple) and k[0] in ("m", "r")]
    assert len(plans) >= 4
    for got in plans:
        pl = got[0] if isinstance(got, tuple) else got
        arrays = (pl.cols, pl.E, pl.D) if isinstance(pl, fuzzy.ReactionPlan) else \
            (pl.cols, pl.lo, pl.hi, pl.W, pl.A, pl.AV, pl.AV2, pl.c, pl.pa, pl.V) if pl.live else ()
        for a in arrays:
            assert not a.flags.writeable


def test_the_row_s_content_caches_are_bounded_oldest_first():
    """Plans and structures kept by content across a row's versions: at most 64 of each,
    the oldest given up first (70 inputs of different active sets build 70)."""
    space = _space()
    core = Core(space, max_rt=4, max_lt=2)
    core.learn(parse_rule("IF prob IS large_pos THEN ddist IS large_pos", space), 0)
    row = core.rows["rt"]
    props = (P.DIST, P.PROB, P.ITER, P.DTHETA, P.SIR, P.POS, P.EDGE)
    subsets = [[p for b, p in enumerate(props) if k >> b & 1] for k in range(1, 2 ** len(props))]
    subsets = [s for s in subsets if P.PROB in s][:70]
    assert len(subsets) == 64  # the subsets with PROB: 2^6
    subsets += [[P.PROB, P.RXSS], [P.PROB, P.RXSS, P.DIST], [P.PROB, P.RXSS, P.ITER], [P.PROB, P.RXSS, P.DTHETA],
                [P.PROB, P.RXSS, P.SIR], [P.PROB, P.RXSS, P.POS]]
    firsts = []
    for k, s in enumerate(subsets):
        po = PropertyObject(RT)
        for p in s:
            po.set(p, np.full(PropertySpace.cols(p).stop - PropertySpace.cols(p).start, 0.5))
        core.react(po.as_batch())
        if k == 0:
            firsts = (next(iter(row._structures)), next(iter(row._by_content)))
    assert len(row._structures) == 64 and len(row._by_content) == 64
    assert firsts[0] not in row._structures and firsts[1] not in row._by_content


def test_a_plan_is_found_by_content_after_everything_was_dropped():
    """row.changed() drops every plan of the row's version (an edit in place, an
    adoption); REACT then finds the plan of the unchanged clusters by their content, the
    same object, not another build."""
    rng = np.random.default_rng(9)
    space = _space()
    core = _core(space, rng, n_rules=4)
    stim = _stimuli(space, rng, 200)
    core.react(SensedBatch(stim))
    row = core.rows["rt"]
    mkey = next(k for k in row._eplans if isinstance(k, tuple) and k[0] == "m" and k[3] == RT)
    plan, rplan = row._eplans[mkey], row.reaction_plan(space, RT)[0]
    row.changed()
    assert not row._eplans
    core.react(SensedBatch(stim))
    assert row._eplans[mkey] is plan and row.reaction_plan(space, RT)[0] is rplan
    assert row.effect_types() is row.effect_types() and row.selection(True, RT) is row.selection(True, RT)
    assert not row.selection(True, RT).flags.writeable and not row.selection(False).flags.writeable


def test_a_constraint_replacing_a_constraint_keeps_the_stimuli_plans():
    """A full row whose only unprotected clusters are constraint rules: a new constraint
    far from them replaces one of them, and the stimuli's plans (another type) stay."""
    space = _space()
    core = Core(space, max_rt=4, max_lt=2)
    for text in ("IF prob IS large_pos THEN ddist IS large_pos", "IF dist IS 0 THEN ddist IS large_neg"):
        mo = parse_rule(text, space)
        mo.protected = True
        core.learn(mo, 0)
    core.learn(_cons(300.0, -200.0), 1)
    core.learn(_cons(-3000.0, 2500.0), 2)
    row = core.rows["rt"]
    assert len(row) == row.capacity
    rng = np.random.default_rng(10)
    stim = _stimuli(space, rng, 100)
    core.react(SensedBatch(stim))
    kept = row.reaction_plan(space, RT)
    mkeys = {k: v for k, v in row._eplans.items() if isinstance(k, tuple) and k[0] == "m" and k[3] == RT}
    ev = core.learn(_cons(2500.0, 3000.0), 3)
    assert ev["event"] == "replaced" and row.items[ev["slot"]].condition.type == IRT
    assert row.reaction_plan(space, RT) is kept
    assert all(row._eplans.get(k) is v for k, v in mkeys.items())
    _same(core.react(SensedBatch(stim)), _reference_react(core, stimulus_batch(stim)))


def test_react_takes_the_fused_path_even_for_one_rule_and_one_effect_column():
    """REACT of stimuli goes through the row's plans (the fused path, whose reaction
    carries its columns' positions) for one rule with one effect column too, in one go
    and in blocks; an input type no rule has gives a null reaction with no clusters."""
    space = _space()
    core = Core(space, max_rt=3, max_lt=2)
    core.learn(parse_rule("IF prob IS large_pos THEN ddist IS large_pos", space), 0)
    rng = np.random.default_rng(11)
    for S in (3, 500):
        stim = _stimuli(space, rng, S)
        r = core.react(SensedBatch(stim))
        assert r.col_index is not None and len(r.cluster_ids) == 1 and len(r.cols) == 1
        _same(r, _reference_react(core, stimulus_batch(stim)))
    r = core.react(PropertyObject(IRT).set(P.DPOS, [100.0, 50.0, 0.0]).as_batch())
    assert r.cluster_ids == [] and r.strengths.shape == (1, 0) and r.null and r.indicator.tolist() == [0.0]
    # stimuli sharing no property with the rule: its plan is not live, m 0, a null reaction
    r = core.react(PropertyObject(RT).set(P.EDGE, 500.0).as_batch())
    assert r.col_index is not None and r.null and r.strengths.tolist() == [[0.0]]


def test_the_listing_variant_reacts_to_rules_and_learns_against_everything():
    """The listing's variant (its own membership): REACT's indicator is over the rules
    alone, a remembered stimulus that matches the input better does not count; LEARN
    compares with every cluster, so the same stimulus learned again merges into its
    memory."""
    space = _space()
    core = Core(space, max_rt=4, max_lt=2, variant="listing")
    core.learn(parse_rule("IF prob IS large_pos THEN ddist IS large_pos", space), 0)
    seen = PropertyObject(RT).set(P.PROB, 0.3).set(P.DIST, 2000.0)
    assert core.learn(MemoryObject(seen.copy(), None), 1)["event"] == "created"
    r = core.react(seen.as_batch())
    rule = core.rows["rt"].items[0].condition
    by_rule = membership(space, seen.values[None], seen.active, RT, rule.values[None], rule.active[None],
                         np.array([RT]), "listing")
    assert r.indicator[0] == by_rule[0, 0] < 1.0 and r.cluster_ids == [core.rows["rt"].ids[0]]
    assert core.learn(MemoryObject(seen.copy(), None), 2)["event"] == "merged"
