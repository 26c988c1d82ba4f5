"""The generated grid world and the change schedules."""

import numpy as np
import pytest

from bbn.world.gridworld import (
    ACTIONS,
    MOVES,
    GridConfig,
    follows_path,
    intended_cell,
    make_gridworld,
    reachable_cells,
    to_relative,
)
from bbn.world.mdp import ArrayWorld, TabularMDP, load_world, policy_iteration, save_world
from bbn.world.schedules import PeriodicChange, SingleChange, random_derangement
from bbn.world.slots import SlotWorld


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_support_only_on_reachable_cells_and_intended_move_most_likely(seed):
    mdp, _ = make_gridworld(seed, GridConfig(require_path=False))
    S, A = mdp.n_states, mdp.n_actions
    for s in range(S):
        cells = reachable_cells(s, (5, 5))
        outside = np.setdiff1d(np.arange(S), cells)
        assert np.all(mdp.P[s][:, outside] == 0)
        for a in range(A):
            target = intended_cell(s, a, (5, 5))
            assert mdp.P[s, a, target] == mdp.P[s, a].max()
    np.testing.assert_allclose(mdp.P.sum(axis=2), 1.0)


def test_layout_rewards_start_goal():
    mdp, _ = make_gridworld(0)
    assert mdp.start == 0 and mdp.horizon == 30
    assert mdp.R[14] == 1.0
    assert set(np.flatnonzero(mdp.R == -1.0)) == {6, 7, 8, 12}
    assert np.count_nonzero(mdp.R) == 5
    assert mdp.layout.red == (6, 7, 8, 12)  # red cells default to the gray cells
    assert ACTIONS == ("up", "down", "left", "right", "stay") and len(MOVES) == 5


def test_intended_cells_at_walls():
    assert intended_cell(0, 0, (5, 5)) == 0  # up from the top-left corner: stay
    assert intended_cell(0, 1, (5, 5)) == 5
    assert intended_cell(14, 3, (5, 5)) == 14
    assert reachable_cells(0, (5, 5)) == [0, 1, 5]
    assert len(reachable_cells(12, (5, 5))) == 5


def test_required_path_is_optimal_and_draws_are_counted():
    cfg = GridConfig()
    mdp, n = make_gridworld(3, cfg)
    assert n >= 1
    _, V = policy_iteration(mdp.r_sa, mdp.P, cfg.gamma)
    Q = mdp.r_sa + cfg.gamma * mdp.P @ V
    assert follows_path(Q, cfg.path, cfg.shape)


def test_noisy_cells_are_noisier():
    """alpha = 1 spreads mass; alpha = 0.1 concentrates it on the intended move."""
    peaks = {True: [], False: []}
    for seed in range(5):
        mdp, _ = make_gridworld(seed, GridConfig(require_path=False))
        for s in (1, 3, 11, 13, 2, 10, 16, 18):
            peaks[s in (1, 3, 11, 13)].append(mdp.P[s].max(axis=1).mean())
    assert np.mean(peaks[True]) < np.mean(peaks[False])


def test_derangement_has_no_fixed_point():
    rng = np.random.default_rng(0)
    for n in (2, 3, 5, 8):
        for _ in range(50):
            sigma = random_derangement(n, rng)
            assert np.all(sigma != np.arange(n)) and sorted(sigma) == list(range(n))
    with pytest.raises(ValueError, match="`n`"):
        random_derangement(1, rng)


def test_single_change_permutes_actions_of_red_cells_only(grid_world):
    P = grid_world.P.copy()
    SingleChange(step=900).apply(P, 900, np.random.default_rng(0), grid_world.layout)
    for s in range(25):
        if s in (6, 7, 8, 12):
            assert not np.allclose(P[s], grid_world.P[s])
            # the same set of rows, reordered with no action keeping its own
            for a in range(5):
                assert not np.array_equal(P[s, a], grid_world.P[s, a])
                assert any(np.array_equal(P[s, a], grid_world.P[s, b]) for b in range(5))
        else:
            assert np.array_equal(P[s], grid_world.P[s])
    np.testing.assert_allclose(P.sum(axis=2), 1.0)


@pytest.mark.parametrize(
    "schedule",
    [PeriodicChange(period=200, frame="relative"), SingleChange(step=900, mode="swap-states", frame="relative")],
)
def test_swaps_keep_rows_distributions_in_the_relative_frame(grid_world, schedule):
    P = grid_world.P.copy()
    rng = np.random.default_rng(1)
    for _ in range(10):
        schedule.apply(P, 200, rng, grid_world.layout)
        np.testing.assert_allclose(P.sum(axis=2), 1.0)
        assert np.all(P >= 0)
    # each red cell now carries one of the red cells' relative-move matrices
    rel_before = [to_relative(grid_world.P[s], s, (5, 5)) for s in (6, 7, 8, 12)]
    for s in (6, 7, 8, 12):
        rel = to_relative(P[s], s, (5, 5))
        assert any(np.allclose(rel, r) for r in rel_before)
        assert np.isclose(P[s].sum(), 5.0)


def test_relative_swap_rejects_border_cells(grid_world):
    with pytest.raises(ValueError, match="`red`"):
        PeriodicChange(period=200, cells=(0, 6), frame="relative").apply(
            grid_world.P.copy(), 200, np.random.default_rng(0), grid_world.layout
        )


@pytest.mark.parametrize(
    "schedule", [PeriodicChange(period=200), SingleChange(step=900, mode="swap-states")], ids=["periodic", "single"]
)
def test_swaps_move_whole_distributions_by_default(grid_world, schedule):
    """The default swap (absolute frame) moves each red cell's P[s, a, :] unchanged to another red cell."""
    P = grid_world.P.copy()
    schedule.apply(P, 900, np.random.default_rng(2), grid_world.layout)
    moved = [s for s in (6, 7, 8, 12) if not np.array_equal(P[s], grid_world.P[s])]
    assert len(moved) >= 2
    for s in moved:
        assert any(np.array_equal(P[s], grid_world.P[t]) for t in (6, 7, 8, 12) if t != s)
    assert all(np.array_equal(P[s], grid_world.P[s]) for s in range(25) if s not in (6, 7, 8, 12))
    with pytest.raises(ValueError, match="frame"):
        PeriodicChange(period=200, frame="sideways")


def test_periodic_change_steps():
    assert PeriodicChange(period=200).change_steps(1000) == [200, 400, 600, 800]
    assert SingleChange(step=900).change_steps(3000) == [900]
    assert SingleChange(step=900).change_steps(500) == []


def test_tabular_mdp_validation():
    P = np.full((2, 1, 2), 0.5)
    with pytest.raises(ValueError, match="`P`"):
        TabularMDP(P=np.ones((2, 2)), R=np.zeros(2))
    with pytest.raises(ValueError, match="`P`"):
        TabularMDP(P=P * 2, R=np.zeros(2))
    with pytest.raises(ValueError, match="`P`"):
        TabularMDP(P=-P, R=np.zeros(2))
    with pytest.raises(ValueError, match="`R`"):
        TabularMDP(P=P, R=np.zeros(3))
    with pytest.raises(ValueError, match="`start`"):
        TabularMDP(P=P, R=np.zeros(2), start=5)
    bad = P.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        TabularMDP(P=bad, R=np.zeros(2))


def test_world_round_trip(tmp_path, grid_world):
    path = tmp_path / "w.npz"
    save_world(grid_world, path)
    back = load_world(path)
    assert np.array_equal(back.P, grid_world.P) and np.array_equal(back.R, grid_world.R)
    assert back.start == grid_world.start and back.horizon == grid_world.horizon
    assert back.layout == grid_world.layout


def test_both_layouts_share_one_world_base(grid_world):
    """`TabularMDP` and `SlotWorld` are `ArrayWorld`s: read-only arrays, the run loop's sampler
    (`cumulative`) and `next_state` (dense: the index itself; slots: the successor table)."""
    slot = SlotWorld.from_dense(grid_world)
    for w in (grid_world, slot):
        assert isinstance(w, ArrayWorld) and (w.n_states, w.n_actions) == (25, 5)
        assert not w.P.flags.writeable and not w.R.flags.writeable
        batch = np.stack([w.P, w.P])
        assert np.array_equal(w.cumulative(batch)[1], w.cumulative())  # any leading axes, row by row
        assert (w.cumulative()[..., -1] == 1.0).all()
    s, k = np.array([0, 12]), np.array([1, 2])
    assert np.array_equal(grid_world.next_state(s, k), k)
    assert np.array_equal(slot.next_state(s, k), slot.succ[s, k])
