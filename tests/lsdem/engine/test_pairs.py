"""PairArrays (lsdem.engine.pairs): springs carried across rebuilds, grown slots, and checkpoints
that restore grown slots bit for bit."""

import dataclasses

import numpy as np
import pytest

from lsdem import SimulationError
from lsdem.engine.broadphase import carried, pair_keys
from lsdem.engine.pairs import PairArrays
from lsdem.engine.scene import EngineOptions
from lsdem.engine.simulation import Simulation


def _arrays(slots=2):
    pa = PairArrays(slots, n_chunks=1, scratch_width=4, scratch_columns=9)
    pa.set_pairs(np.array([0, 0, 1]), np.array([1, 2, 2]))
    pa.hist_key[:] = np.arange(3 * slots).reshape(3, slots)
    pa.hist_xi[:] = np.arange(9 * slots).reshape(3, slots, 3)
    return pa


def test_springs_follow_their_pairs_across_a_rebuild():
    pa = _arrays()
    old = pair_keys(pa.pair_i, pa.pair_j, 4)
    new_i, new_j = np.array([1, 0, 0]), np.array([2, 3, 1])  # (0, 2) gone, (0, 3) new
    where, hit = carried(old, pair_keys(new_i, new_j, 4))
    key, xi = pa.hist_key.copy(), pa.hist_xi.copy()
    pa.set_pairs(new_i, new_j, where, hit)
    np.testing.assert_array_equal(pa.hist_key[0], key[2])
    np.testing.assert_array_equal(pa.hist_xi[2], xi[0])
    np.testing.assert_array_equal(pa.hist_key[1], [-1, -1])
    assert pa.out_f.shape == (3, 3) and not pa.pair_skip.any() and np.isinf(pa.out_gap).all()


def test_grown_slots_keep_the_springs_and_stop_at_the_limit():
    pa = _arrays()
    key = pa.hist_key.copy()
    pa.grow_slots(limit=8, step=5)
    assert pa.n_slots == 4 and pa.hk_out.shape == (3, 4) and pa.scratch_claim.shape == (1, 4)
    np.testing.assert_array_equal(pa.hist_key[:, :2], key)
    np.testing.assert_array_equal(pa.hist_key[:, 2:], -1)
    pa.grow_slots(limit=5, step=5)
    assert pa.n_slots == 5
    pa.out_status[1] = 1
    with pytest.raises(SimulationError, match=r"step 7: pair \(0, 2\) has more than 5 friction contacts"):
        pa.grow_slots(limit=5, step=7)


def test_to_and_from_arrays_round_trip_with_grown_slots():
    pa = _arrays()
    pa.grow_slots(limit=8, step=0)
    pa.out_e[:] = 3.0
    back = PairArrays(2, n_chunks=1, scratch_width=4, scratch_columns=9)
    back.from_arrays(pa.to_arrays())
    assert back.n_slots == 4 and back.hk_out.shape == (3, 4) and back.scratch_claim.shape == (1, 4)
    for name in ("pair_i", "pair_j", "hist_key", "hist_xi", "hist_pt", "out_e"):
        np.testing.assert_array_equal(getattr(back, name), getattr(pa, name))


def test_checkpoint_after_slots_grew_continues_bit_for_bit(tmp_path):
    from test_simulation import gas_scene

    scene, pk = gas_scene(n=20, friction=0.4, restitution=0.6, gravity=(0, 0, -9.81), box=0.15, speed=1.0)
    scene = dataclasses.replace(scene, options=EngineOptions(max_contacts=1))
    ref = Simulation(scene, pk)
    ref.step(2000)
    first = Simulation(scene, pk)
    first.step(1000)
    assert first.pairs.n_slots > 1  # per-node friction needed more than one slot
    again = Simulation.from_checkpoint(first.save_checkpoint(tmp_path / "ck.h5"), scene, pk)
    assert again.pairs.n_slots == first.pairs.n_slots
    again.step(1000)
    np.testing.assert_array_equal(again.state.position, ref.state.position)
    np.testing.assert_array_equal(again.state.angular_momentum, ref.state.angular_momentum)
