"""The registry of scene kinds: every entry's template and sections agree, scene files accept the
fields of lsdem.Material, and ``lsdem check`` builds the scene ``lsdem simulate`` starts with."""

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest

import lsdem
from pipelines import scene_kinds as K
from pipelines.errors import PipelineError
from pipelines.scene_spec import load_scene_file, spec_from_dict, template_path

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = ROOT / "data_samples" / "sample_library.h5"


@pytest.mark.parametrize("name", K.builtin_scenes())
def test_every_template_is_a_scene_of_its_kind_with_known_sections(name):
    kind = K.scene_kind(name)
    path = template_path(name)
    assert path.name == kind.template
    data = tomllib.loads(path.read_text())
    assert data["kind"] == name
    sections = {k for k, v in data.items() if isinstance(v, dict)} - {"material"}
    common = {"time_step": K.TIME_STEP, "contact": K.CONTACT}
    assert sections <= set(kind.sections) | set(common)
    for section in sections:
        defaults = kind.sections.get(section, common.get(section))
        assert set(data[section]) == set(defaults), section  # every key of the section, with its meaning
    spec = load_scene_file(path, library=LIBRARY)
    assert spec.kind == name and set(spec.sections) == set(K.all_sections())
    assert kind.layout is not None and kind.phases


def test_the_registry_lists_the_kinds_of_the_messages():
    assert list(K.KINDS) == ["deposit", "replay", "oedometer", "triaxial", "simple_shear", "custom"]
    assert K.builtin_scenes() == ("deposit", "replay", "oedometer", "triaxial", "simple_shear")
    with pytest.raises(PipelineError, match=r"built-in scenes are deposit, replay, oedometer, triaxial, simple_shear"):
        template_path("custom")
    with pytest.raises(PipelineError, match="unknown scene kind 'shear'"):
        K.scene_kind("shear")


@pytest.mark.parametrize("bad", [-1, 1.5, "four"])
def test_a_bad_contact_refinement_names_its_field(bad, tmp_path):
    with pytest.raises(PipelineError, match=r"s\.toml: contact\.refinement"):
        spec_from_dict({"kind": "deposit", "contact": {"refinement": bad}}, tmp_path / "s.toml", library=LIBRARY)


def test_scene_files_accept_every_material_field_and_nothing_else(tmp_path):
    fields = {f.name: f.default for f in dataclasses.fields(lsdem.Material) if f.name != "name"}
    spec = spec_from_dict({"kind": "deposit", "material": fields}, tmp_path / "s.toml", library=LIBRARY)
    assert spec.material == fields
    with pytest.raises(PipelineError, match=r"material: unknown keys \['name'\]"):
        spec_from_dict({"kind": "deposit", "material": {"name": "sand"}}, tmp_path / "s.toml", library=LIBRARY)


@pytest.mark.parametrize("name", ["deposit", "replay"])
def test_check_builds_the_scene_the_simulation_settles(name, tmp_path, monkeypatch):
    """``lsdem check`` and the settling phase of ``lsdem simulate`` build one scene: same grains,
    poses, material, walls and time step; ``[contact] refinement`` reaches every phase but the
    replay's relaxation, whose volumetric node sum is the potential its balance measures."""
    from pipelines import scene_phases
    from pipelines.simulate import scene_for_check, simulate

    class Built(Exception):
        pass

    built = []
    make_sim = scene_phases.make_sim

    def record(scene, packed, spec):
        built.append(scene)
        if len(built) == (2 if name == "replay" else 1):  # the settling scene: stop there
            raise Built
        return make_sim(scene, packed, spec)

    monkeypatch.setattr(scene_phases, "make_sim", record)
    monkeypatch.setattr(scene_phases, "run_phase", lambda *args, **kwargs: None)
    small = tmp_path / "scene.toml"
    text = template_path(name).read_text().replace('count = "auto"', "count = 12")
    small.write_text(text.replace("refinement = 0", "refinement = 4"))  # [contact], in every phase
    spec = load_scene_file(small, library=LIBRARY)
    with pytest.raises(Built):
        simulate(spec, tmp_path / "run")
    checked, _ = scene_for_check(small, LIBRARY)
    settling = built[-1]
    if name == "replay":  # the settling phase starts where the relaxation left the grains: here unmoved
        assert built[0].gravity == (0.0, 0.0, 0.0) and built[0].materials[0].normal_law == "volumetric"
    np.testing.assert_array_equal(checked.particles.shape_id, settling.particles.shape_id)
    np.testing.assert_allclose(checked.particles.position, settling.particles.position)
    np.testing.assert_allclose(checked.particles.orientation, settling.particles.orientation)
    assert checked.materials == settling.materials
    assert checked.walls == settling.walls
    assert checked.gravity == settling.gravity and checked.time_step == settling.time_step
    relaxation = built[:1] if name == "replay" else []
    assert all(s.options.contact_refinement == 0 for s in relaxation)
    assert all(s.options.contact_refinement == 4 for s in built[len(relaxation) :])
    assert checked.options.contact_refinement == 4


def test_every_phase_of_the_oedometer_takes_the_contact_refinement(tmp_path, monkeypatch):
    # the compression builds its own taller box: it takes the [contact] refinement too
    from pipelines import scene_phases
    from pipelines.simulate import simulate

    built = []
    make_sim = scene_phases.make_sim

    def record(scene, packed, spec):
        built.append(scene)
        return make_sim(scene, packed, spec)

    class Done(Exception):
        pass

    def stop_after_two(*args, **kwargs):
        if len(built) == 2:
            raise Done

    monkeypatch.setattr(scene_phases, "make_sim", record)
    monkeypatch.setattr(scene_phases, "run_phase", stop_after_two)
    small = tmp_path / "scene.toml"
    text = template_path("oedometer").read_text().replace('count = "auto"', "count = 12")
    small.write_text(text.replace("refinement = 0", "refinement = 4"))
    with pytest.raises(Done):
        simulate(load_scene_file(small, library=LIBRARY), tmp_path / "run")
    assert len(built) == 2 and any(w.name == "top plate" for w in built[1].walls)
    assert [s.options.contact_refinement for s in built] == [4, 4]


@pytest.mark.parametrize("name", ["triaxial", "simple_shear"])
def test_check_builds_the_periodic_cell_the_consolidation_starts_with(name, tmp_path):
    from pipelines.simulate import scene_for_check

    small = tmp_path / "scene.toml"
    text = template_path(name).read_text().replace('count = "auto"', "count = 300")
    small.write_text(text.replace("refinement = 0", "refinement = 4"))
    scene, packed = scene_for_check(small, LIBRARY)
    assert scene.options.contact_refinement == 4
    assert scene.cell is not None and scene.walls == () and scene.gravity == (0.0, 0.0, 0.0)
    assert scene.cell.stress == {"xx": 1e5, "yy": 1e5, "zz": 1e5}
    assert scene.particles.n == 300
    assert scene.materials[0].friction == 0.0  # the consolidation friction of the template
