"""The contact-surrogate gate in the engine: skipping, the online audit, fallbacks.

The surrogates here are constant networks (zero weights, one bias), so what the gate must do
is known exactly: a surrogate that calls every pair unsafe changes nothing, one that calls every
pair safe skips every gated pair, and a full audit then reproduces the exact run while counting
as misses exactly the contacts that form between two exact checks.
"""

import warnings

import numpy as np
import pytest
from _shapes import two_ellipsoids

import lsdem
from lsdem.engine.scene import EngineOptions, Material, Particles, Scene, TimeStep, place_random
from lsdem.engine.simulation import Simulation
from lsdem.learned.surrogate import N_POSE, Surrogate, library_fingerprint, save_surrogate, shape_support

lib = two_ellipsoids
STEPS = 400


def constant(pk, probability_logit, delta=0.0, fingerprint=None):
    """A surrogate whose logit is ``probability_logit`` for every pair."""
    n_in = N_POSE + 2
    start, points = shape_support(pk)
    return Surrogate(
        weights=(np.zeros((1, n_in)),),
        biases=(np.array([float(probability_logit)]),),
        shape_table=np.zeros((pk.n_shapes, 1)),
        bounding_radius=pk.bounding_radius.copy(),
        support_start=start,
        support_points=points,
        feature_mean=np.zeros(n_in),
        feature_std=np.ones(n_in),
        threshold=0.5,
        delta=delta,
        library_fingerprint=fingerprint or library_fingerprint(pk),
        lsdem_version=lsdem.__version__,
    )


def scene(audit=0.05, budget=1e-3, surrogate_path=None):
    """14 ellipsoids converging on the centre: contacts form and break during the run."""
    placed = place_random(lib().bounding_radius, 14, (0, 0, 0), (0.14, 0.14, 0.14), seed=3, material="m")
    vel = 8.0 * (placed.position.mean(0) - placed.position)
    parts = Particles.at(placed.shape_id, placed.position, orientation=placed.orientation, velocity=vel, material="m")
    opts = EngineOptions(
        overlap_tolerance=10.0, surrogate_audit=audit, surrogate_miss_budget=budget, surrogate=surrogate_path
    )
    return Scene(
        parts, (Material("m", kn=2e4, restitution=0.5, friction=0.3),), options=opts, time_step=TimeStep(safety=0.05)
    )


def run_exact():
    sim = Simulation(scene(), lib())
    contact = []
    for _ in range(STEPS):
        sim.step(1)
        contact.append(
            dict.fromkeys(
                zip(sim.pair_i[sim.pairs.out_e[:, 7] > 0].tolist(), sim.pair_j[sim.pairs.out_e[:, 7] > 0].tolist())
            )
        )
    return sim, contact


def test_unsafe_surrogate_changes_nothing():
    exact, _ = run_exact()
    sim = Simulation(scene(), lib(), surrogate=constant(lib(), +40.0, delta=0.1))
    sim.step(STEPS)
    rep = sim.gate.report()
    assert rep["candidates"] > 0 and rep["skipped"] == 0 and rep["audited"] == 0
    np.testing.assert_array_equal(sim.state.position, exact.state.position)
    np.testing.assert_array_equal(sim.state.angular_momentum, exact.state.angular_momentum)


def test_shadow_run_is_exact_and_counts_every_contact_it_would_miss():
    exact, contact = run_exact()
    # a surrogate calling every pair safe, with delta = 0, would never check a pair again once
    # it is apart at a check (the start): every contact step of the run would be missed
    would_miss = sum(len(c) for c in contact)
    assert would_miss >= 10
    sim = Simulation(scene(audit=1.0, budget=0.999), lib(), surrogate=constant(lib(), -40.0, delta=0.0))
    assert sim.gate.shadow
    sim.step(STEPS)
    np.testing.assert_array_equal(sim.state.position, exact.state.position)
    rep = sim.gate.report()
    assert rep["skipped"] == 0 and rep["audited"] == rep["gated"] > 0
    assert rep["misses"] == would_miss
    assert rep["active"] and 0 < rep["max_miss_depth"] < 0.5


def test_audited_misses_are_resolved_exactly_from_then_on():
    """Outside a shadow run an audited miss is remembered: the pair is exact while it is near."""
    exact, contact = run_exact()
    new = sum(len([k for k in contact[s] if k not in contact[s - 1]]) for s in range(1, STEPS))
    sim = Simulation(scene(audit=0.999, budget=0.999), lib(), surrogate=constant(lib(), -40.0, delta=0.0))
    assert not sim.gate.shadow
    sim.step(STEPS)
    rep = sim.gate.report()
    assert 0 < rep["misses"] <= new + 2


def test_audit_switches_a_bad_surrogate_off():
    with pytest.warns(RuntimeWarning, match="switched off at step"):
        sim = Simulation(scene(audit=0.5), lib(), surrogate=constant(lib(), -40.0, delta=0.0))
        sim.step(STEPS)
    rep = sim.gate.report()
    assert not rep["active"] and rep["misses"] >= 1 and rep["switched_off_step"] is not None
    assert rep["skipped"] > 0
    # from the switch on the surrogate skips nothing (pairs proven apart still skip)
    sim.step(10)
    after = sim.gate.report()
    assert after["steps"] == rep["steps"] and after["skipped"] == rep["skipped"]
    assert np.isfinite(sim.state.position).all()


def test_surrogate_of_another_library_falls_back_to_exact():
    exact, _ = run_exact()
    with pytest.warns(RuntimeWarning, match="another library.*checks every pair exactly"):
        sim = Simulation(scene(), lib(), surrogate=constant(lib(), -40.0, fingerprint="0" * 32))
    assert sim.gate is None
    sim.step(STEPS)
    np.testing.assert_array_equal(sim.state.position, exact.state.position)


def test_scene_file_option_loads_and_reports(tmp_path):
    path = save_surrogate(tmp_path / "const.npz", constant(lib(), +40.0, delta=0.1))
    sim = Simulation(scene(surrogate_path=str(path)), lib())
    assert sim.gate is not None and sim.margin == pytest.approx(0.1 * lib().bounding_radius.max())
    res = sim.run(STEPS * sim.dt)
    assert res.surrogate["skipped"] == 0 and res.surrogate["candidates"] > 0
    bad = tmp_path / "missing.npz"
    with pytest.warns(RuntimeWarning, match="missing.npz"):
        sim = Simulation(scene(surrogate_path=str(bad)), lib())
    assert sim.gate is None


def test_bad_gate_options_are_refused():
    from lsdem.errors import SceneError

    with pytest.raises(SceneError, match="surrogate_audit"):
        scene(audit=0.0).validate()
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # the warnings lsdem emits; not a dependency's deprecations
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(SceneError, match="surrogate_miss_budget"):
            scene(budget=1.5).validate()
