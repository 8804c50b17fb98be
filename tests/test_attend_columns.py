"""A fleet's attention over water columns (``org.attend_columns``, docs/notes-search.md
section 40): in a fleet the attention focus is the top N water columns, each by its best
cell; a vessel alone keeps the top N cells. The selection against a reference written
out by hand, then the winners of an ORG that senses four columns of four depth cells."""

import json

import numpy as np
import pytest

from org_agent.factory import make_org
from org_agent.sensing import attention_focus
from schemas.scenario import OrgSpec, Scenario
from world.scenarios import load_scenario
from world.world import Stimuli, VesselState, World


def _reference(ind, n, groups):
    """The top ``n`` groups by their best stimulus (> 0), best first, ties to the lower
    index, one stimulus each: sorted by hand, then walked."""
    order = sorted((i for i in range(len(ind)) if ind[i] > 0), key=lambda i: (-ind[i], i))
    out, seen = [], set()
    for i in order:
        if groups[i] not in seen:
            seen.add(groups[i])
            out.append(i)
    return out[:n]


def test_one_winner_per_group_its_best():
    ind = np.array([0.5, 0.5, 0.9, 0.5, 0.0, 0.7, 0.7])
    groups = np.array([1, 0, 1, 0, 2, 3, 3])
    # group 1's best is 2 (0.9); group 3's are 5 and 6 (0.7: the lower index); group 0's
    # are 1 and 3 (0.5: 1); group 2 holds only a zero, so it has no winner
    for finite in (False, True):
        for size in (0, 2, 3):
            assert list(attention_focus(ind, 3, finite, groups, size)) == [2, 5, 1]
            assert list(attention_focus(ind, 10, finite, groups, size)) == [2, 5, 1]
            assert list(attention_focus(ind, 1, finite, groups, size)) == [2]
            assert list(attention_focus(ind, 0, finite, groups, size)) == []
    # without groups the top cells may share a group: 2, then 5 and 6 (group 3 twice)
    assert list(attention_focus(ind, 3)) == [2, 5, 6]
    # groups without a size: every stimulus looked at (not the top 3, which hold two groups)
    assert list(attention_focus(ind, 3, groups=groups)) == [2, 5, 1]


def test_the_nth_largest_zero_on_the_fast_path_is_no_winner():
    """Two positive indicators of four and n = 3: the third largest is 0, so only the two
    win, on the decision's path (``finite``) too, with groups or without."""
    ind = np.array([0.0, 0.5, 0.0, 0.3])
    for finite in (False, True):
        assert list(attention_focus(ind, 3, finite)) == [1, 3]
        assert list(attention_focus(ind, 3, finite, np.arange(4), 1)) == [1, 3]


def test_the_nth_group_lies_within_n_times_the_group_size():
    """Three stimuli of group 0 above everything else: with group_size 3 the second
    group's best (index 3, rank 4) is still within the 2 x 3 looked at."""
    ind = np.array([0.9, 0.8, 0.7, 0.6, 0.5, 0.4])
    groups = np.array([0, 0, 0, 1, 1, 2])
    assert list(attention_focus(ind, 2, True, groups, 3)) == [0, 3]
    assert list(attention_focus(ind, 3, True, groups, 3)) == [0, 3, 5]


@pytest.mark.parametrize("seed", range(20))
def test_groups_match_the_reference_on_random_indicators(seed):
    rng = np.random.default_rng(seed)
    size = int(rng.integers(1, 6))
    n_groups = int(rng.integers(1, 40))
    groups = np.repeat(np.arange(n_groups), size)[: int(rng.integers(1, n_groups * size + 1))]
    ind = np.round(rng.random(groups.size), 1)  # one decimal: many ties, and some zeros
    ind[rng.random(groups.size) < 0.2] = 0.0
    for n in (1, 3, 10):
        for finite in (False, True):
            assert list(attention_focus(ind, n, finite, groups, size)) == _reference(ind, n, groups)


# four water columns 3 km from a vessel at (11.5, 11.5) km, four depth cells each; the
# east column the richest, then north, west and south (P_ND 0.9, 0.8, 0.7, 0.6); every
# cell at the same distance, bearing-free (dTHETA 0) and SE, so the indicator ranks by
# P_ND alone, and among one column's equal cells by index
_COLUMNS = [((14.5, 11.5), 0.9), ((11.5, 14.5), 0.8), ((8.5, 11.5), 0.7), ((11.5, 8.5), 0.6)]


def _scenario(vessels: int, attend: bool | None = None) -> Scenario:
    org = {} if attend is None else {"attend_columns": attend}  # None: the default
    return Scenario.model_validate({
        "name": "columns", "grid": {"size_m": [24000.0, 24000.0, 195.0], "prior": 0.05},
        "sensing": {"t_physical_m": 3000.0}, "speculation": {"enabled": False}, "run": {"iterations": 2},
        "org": org,
        "vessels": [{"id": f"v{k}", "start_m": [11500.0 + 8000.0 * k, 11500.0, 0.0]} for k in range(vessels)]})


def _stimuli(world: World) -> Stimuli:
    g = world.grid
    idx, pos, prob = [], [], []
    for (x, y), p in _COLUMNS:
        ix, iy = int(x), int(y)  # 1 km cells: the column of the cell centre (x, y) km
        for iz in range(g.nz):
            idx.append(int(g.flat_index(ix, iy, iz)))
            pos.append((x * 1000.0, y * 1000.0, -float(g.depths[iz])))
            prob.append(p)
    idx = np.array(idx)
    o = np.argsort(idx)  # ascending, as the world senses them
    idx, pos, prob = idx[o], np.array(pos)[o], np.array(prob)[o]
    n = idx.size
    vessel = VesselState(position=(11500.0, 11500.0, 0.0), velocity=(0.0, 0.0, 0.0), heading_deg=90.0,
                         sonar_depth_m=30.0)
    return Stimuli(1, vessel, idx, pos, np.full(n, 3000.0), np.zeros(n), np.zeros(n), np.zeros(n), prob,
                   np.zeros(n, dtype=int), np.zeros(n, dtype=bool))


def _winners(vessels: int, attend: bool | None = None) -> list[tuple[float, float, float]]:
    sc = _scenario(vessels, attend)
    w = World(sc)
    org = make_org(sc, w, "v0", seed=0)
    stim = _stimuli(w)
    d = org.decide(stim)
    at = {int(c): k for k, c in enumerate(stim.idx)}
    return [(stim.pos[at[int(c)], 0] / 1000.0, stim.pos[at[int(c)], 1] / 1000.0, stim.prob[at[int(c)]])
            for c in d.winners]


def test_a_fleets_vessel_attends_to_the_four_columns_a_lone_one_to_ten_cells():
    assert OrgSpec().attend_columns is True and OrgSpec().num_objects == 10
    fleet = _winners(2)
    # one cell of each column, richest first: east, north, west, south
    assert [(x, y) for x, y, _ in fleet] == [(14.5, 11.5), (11.5, 14.5), (8.5, 11.5), (11.5, 8.5)]
    # alone: the ten richest cells, the east column's four, the north's four, two of the west
    lone = _winners(1)
    assert [p for _, _, p in lone] == [0.9] * 4 + [0.8] * 4 + [0.7] * 2
    assert len({(x, y) for x, y, _ in lone}) == 3
    # a fleet with the seed's attention: as alone
    assert _winners(2, attend=False) == lone


def test_the_paper_scenarios_keep_the_seeds_attention():
    for name in ("paper-fig13", "paper-fig15", "paper-fig8"):
        assert load_scenario(name).org.attend_columns is False


def test_explain_says_a_fleets_attention_is_over_water_columns(tmp_path):
    """A run of two vessels: every decision's winners lie in distinct columns (the run's
    cell indices over the grid's four depths), and explain names the width in columns;
    a lone vessel's explanation names it without."""
    from services.runs.explain import explain_iteration
    from services.runs.local import run_local

    for vessels in (2, 1):
        sc = _scenario(vessels)
        out = tmp_path / f"k{vessels}"
        run_local(sc, out, seed=0, iterations=3)
        rows = [json.loads(l) for l in (out / "decisions.jsonl").read_text().splitlines()]
        assert rows
        nz = len(sc.grid.depths_m)
        distinct = [len({c // nz for c in r["winners"]}) == len(r["winners"]) for r in rows]
        head = explain_iteration(out, 2, "v0").splitlines()[0]
        if vessels == 2:
            assert all(distinct)
            assert head.endswith("attention width 10 water columns")
        else:
            assert head.endswith("attention width 10")
