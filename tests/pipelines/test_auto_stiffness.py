"""kn = "auto" in the units of the material's normal law: the rules of pipelines.builders and of
the element tests, against their closed forms for two D50 spheres under each law, and a deposit
of Hertz contacts whose first impacts stay as shallow as the rule says."""

import dataclasses
import importlib.util
import math
from pathlib import Path

import pytest

from lsdem import ParticleLibrary
from lsdem.engine.laws.normal import normal_law, sphere_pair_contact
from lsdem.engine.simulation import Simulation
from pipelines import builders as B
from pipelines import element_phases as E
from pipelines.errors import PipelineError
from pipelines.scene_spec import load_scene_file, template_path

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = ROOT / "data_samples" / "sample_library.h5"
D50, M50, G = 4e-4, 2650.0 * math.pi * 4e-4**3 / 6.0, 9.81
SCALES = B.Scales(D50, M50, 100 * M50, 100 * M50 / 2650.0, G)


def _lens_volume(radius, delta):
    """Exact volume of the lens of two spheres of ``radius`` overlapping by ``delta``."""
    d = 2.0 * radius - delta
    return math.pi * (4.0 * radius + d) * (2.0 * radius - d) ** 2 / 12.0


def test_the_volumetric_pair_is_kn_times_the_lens_volume_and_the_patch_laws_their_own_force():
    radius, kn = 0.5 * D50, 3.0
    for delta in (1e-4 * D50, 1e-3 * D50, 1e-2 * D50):
        force, energy = sphere_pair_contact(normal_law("volumetric"), delta, kn, radius)
        assert force == pytest.approx(kn * _lens_volume(radius, delta), rel=2 * delta / D50)
        assert energy == pytest.approx(kn * math.pi * radius * delta**3 / 6.0, rel=1e-9)
    delta = 1e-3 * D50
    assert sphere_pair_contact(normal_law("linear"), delta, kn, radius) == pytest.approx(
        (kn * delta, kn * delta**2 / 2)
    )
    assert sphere_pair_contact(normal_law("hertz"), delta, kn, radius) == pytest.approx(
        (kn * delta**1.5, 0.4 * kn * delta**2.5)
    )


@pytest.mark.parametrize("law", ["linear", "hertz", "volumetric"])
def test_auto_kn_follows_the_static_and_the_impact_rule_of_each_law(law):
    layers, slow, fast = 5.0, 0.01, 5.0  # the static rule sets kn, then the impact rule
    load, delta_s = M50 * G * layers, B.STATIC_OVERLAP * D50
    delta_i = B.IMPACT_OVERLAP * D50
    r_star = D50 / 4.0  # of two D50 spheres
    static = {
        "linear": load / delta_s,
        "hertz": load / delta_s**1.5,
        "volumetric": load / (math.pi * r_star * delta_s**2),
    }[law]
    for v in (slow, fast):
        energy = 0.5 * M50 * v**2
        impact = {
            "linear": 2.0 * energy / delta_i**2,
            "hertz": 2.5 * energy / delta_i**2.5,
            "volumetric": 3.0 * energy / (math.pi * r_star * delta_i**3),
        }[law]
        kn, why = B.auto_stiffness(SCALES, layers, v, law)
        assert kn == pytest.approx(max(static, impact), rel=1e-9)
        assert ("layers" in why) == (static >= impact) == (v == slow)


def test_the_relaxation_and_the_element_tests_carry_the_force_of_their_law():
    delta = B.RELAX_REFERENCE_OVERLAP * D50
    k, _ = B.relax_stiffness(2.0, SCALES)  # linear: kn delta = k pi R* delta^2
    assert k == pytest.approx(2.0 / (math.pi * 0.25 * D50 * delta), rel=1e-12)
    k_hertz, _ = B.relax_stiffness(2.0, SCALES, "hertz")
    assert k_hertz * math.pi * 0.25 * D50 * delta**2 == pytest.approx(2.0 * delta**1.5, rel=1e-9)

    spec = load_scene_file(template_path("triaxial"), library=LIBRARY)
    kappa = float(spec.sections["specimen"]["stiffness_number"])
    p = float(spec.sections["consolidation"]["pressure"])
    for law, closed in (
        ("linear", kappa * p * D50),
        ("hertz", p * D50**2 / (D50 / kappa) ** 1.5),
        ("volumetric", p * D50**2 / (math.pi * 0.25 * D50 * (D50 / kappa) ** 2)),
    ):
        law_spec = dataclasses.replace(spec, material={**spec.material, "normal_law": law})
        assert E.stiffness(law_spec, SCALES)[0] == pytest.approx(closed, rel=1e-9)


def test_a_law_whose_force_is_not_proportional_to_kn_asks_for_kn():
    import numba as nb

    from lsdem.engine.laws.normal import NormalLaw, registered

    @nb.njit
    def stiffening(delta, k):
        return k * k * delta, k * k, 0.5 * k * k * delta * delta

    law = NormalLaw("stiffening", stiffening, False, lambda s: s.kn, "N/m")
    with registered(law), pytest.raises(PipelineError, match=r"give material\.kn for the 'stiffening' law"):
        B.auto_stiffness(SCALES, 5.0, 1.0, "stiffening")


def test_a_hertz_deposit_with_auto_kn_lands_as_shallow_as_its_impact_rule(tmp_path):
    """A deposit of sample grains with ``normal_law = "hertz"`` and ``kn = "auto"`` took the
    linear law's kn (N/m) as N/m^1.5 and its grains sank through each other at the first impacts;
    its contacts now overlap by about the rule's 10 % of D50 at most."""
    text = template_path("deposit").read_text().replace('count = "auto"', "count = 20")
    text = text.replace('normal_law = "linear"', 'normal_law = "hertz"')
    path = tmp_path / "deposit.toml"
    path.write_text(text)
    spec = load_scene_file(path, library=LIBRARY)
    library = ParticleLibrary.load(LIBRARY)
    s = B.setup(spec, library, B.deposit_layout)
    assert s.material.normal_law == "hertz"
    sim = Simulation(s.scene(), library.packed, parallel=False)
    deepest = 0.0
    while sim.time < s.fall_time:
        sim.run(0.1 * s.fall_time)
        deepest = max(deepest, sim.max_depth())
    assert 0.0 < deepest < 1.5 * B.IMPACT_OVERLAP * s.scales.d50


def test_the_sample_scenes_are_the_templates_on_the_sample_library():
    spec = importlib.util.spec_from_file_location("make_samples", ROOT / "data_samples" / "make_samples.py")
    make_samples = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_samples)
    for kind in make_samples.SCENES:
        assert (ROOT / "data_samples" / f"{kind}.toml").read_text() == make_samples.sample_scene(kind), kind
