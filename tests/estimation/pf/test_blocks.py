"""The estimator's blocks: each block of 64 drivers draws from its own child stream and is
gridded over its own frames, so ``workers=N`` gives the same bits for any N and a block's
result depends on nothing but its own vehicles and the seed (filter.run's docstring)."""
from __future__ import annotations

import numpy as np
import pytest

from sumo_pf.cli import main
from sumo_pf.estimation.config import default_config
from sumo_pf.estimation.pf import estimate as E
from sumo_pf.estimation.pf import filter as pf_filter
from sumo_pf.estimation.pf.observations import from_tracks, window_rows
from sumo_pf.scenario.folder import Scenario

from tests.helpers import ROOT

SAMPLE = ROOT / "scenarios" / "i80-sample"


@pytest.fixture(scope="module")
def tracks():
    return Scenario.load(SAMPLE).tracks


@pytest.fixture(scope="module")
def late(tracks) -> list[int]:
    """The drivers who enter after the window's first 6 s: their block's frames start later."""
    first = tracks.df.groupby("vehicle_id")["frame"].min()
    return first.index[first > tracks.frames[0] + 60].tolist()


def _same(a: E.DriverEstimates, b: E.DriverEstimates) -> None:
    assert a.drivers.equals(b.drivers)
    assert np.array_equal(a.theta, b.theta) and np.array_equal(a.weights, b.weights)


@pytest.mark.parametrize("mode", ["default", "paper"])
def test_two_workers_give_the_same_bits_as_one(tracks, mode) -> None:
    cfg = default_config(mode, n_particles=100)
    one = E.estimate(tracks, config=cfg, seed=5, workers=1)
    assert len(one.drivers) > pf_filter.BLOCK  # more than one block, or the test says nothing
    _same(one, E.estimate(tracks, config=cfg, seed=5, workers=2))
    # and a different seed is a different result (the streams do come from the seed)
    assert not np.array_equal(one.theta, E.estimate(tracks, config=cfg, seed=6).theta)


@pytest.mark.parametrize("mode", ["default", "paper"])
def test_blocks_over_their_own_frames_equal_the_whole_window(tracks, late, mode) -> None:
    """estimate() grids each block over its own frames; filter.run on the dense
    whole-window arrays (the old path) must give the same bits."""
    cfg = default_config(mode, n_particles=100)
    rows = window_rows(tracks, *tracks.frames, late)
    assert rows.block(0, rows.n_vehicles).n_frames < tracks.frames[1] - tracks.frames[0] + 1
    _same(E.estimate(tracks, vehicles=late, config=cfg, seed=2),
          E.estimate_observations(from_tracks(tracks, *tracks.frames, late), config=cfg, seed=2))
    _same(E.estimate(tracks, config=cfg, seed=2),
          E.estimate_observations(from_tracks(tracks, *tracks.frames), config=cfg, seed=2))


def test_a_block_depends_only_on_its_vehicles_and_its_stream(tracks) -> None:
    cfg = default_config(n_particles=100)
    whole = E.estimate(tracks, config=cfg, seed=9)
    obs = from_tracks(tracks, *tracks.frames)
    lo, hi = pf_filter.block_bounds(obs.n_vehicles)[1]
    alone = pf_filter.run(E.make_model(cfg), obs.subset(np.arange(lo, hi)), 100,
                          np.random.default_rng(9).spawn(2)[1], ess_threshold=0.5,
                          final_moves=cfg.n_final_moves)
    assert np.array_equal(alone.state.theta, whole.theta[lo:hi])


def test_a_block_is_gridded_over_its_own_frames_only(tracks, late) -> None:
    rows = window_rows(tracks, *tracks.frames, late)
    whole = from_tracks(tracks, *tracks.frames, late)
    lo, hi = 3, 20
    blk = rows.block(lo, hi)
    sub = whole.subset(np.arange(lo, hi))
    j = np.searchsorted(whole.frames, blk.frames)
    assert blk.n_frames < whole.n_frames and blk.frames[0] > whole.frames[0]
    assert sub.present[:, np.setdiff1d(np.arange(whole.n_frames), j)].sum() == 0
    for name in ("s", "v", "a", "lead_s", "lead_v", "lead_length"):
        np.testing.assert_array_equal(getattr(blk, name), getattr(sub, name)[:, j])
    np.testing.assert_array_equal(blk.lead_unknown, sub.lead_unknown[:, j])


def test_cli_workers_same_bytes(tmp_path) -> None:
    outs = []
    for n in (1, 2):
        out = tmp_path / f"d{n}.csv"
        assert main(["estimate", "--scenario", str(SAMPLE), "--particles", "50",
                     "--workers", str(n), "--out", str(out)]) == 0
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]


def test_workers_below_one_is_refused(tracks) -> None:
    from sumo_pf.errors import InputError
    with pytest.raises(InputError, match="workers"):
        E.estimate(tracks, workers=0)
    assert main(["estimate", "--scenario", str(SAMPLE), "--workers", "0", "--out", "x.csv"]) == 2
