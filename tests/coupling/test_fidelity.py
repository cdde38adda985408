"""Fidelity presets (coupling.fidelity): a preset sets its keys, a key the scene sets itself
wins and the resolved config says so, an unknown preset names the valid ones."""
import tomllib
from pathlib import Path

import pytest

from coupling.config import dumps_toml, load_scene, parse_scene, resolved_dict
from coupling.fidelity import PRESETS
from coupling.schema import ConfigError

ROOT = Path(__file__).resolve().parents[2]
TOY = ROOT / "tests/coupling/scenes/toy_coupled.toml"
FLUID_ONLY = ROOT / "configs/hydrostatic_2d.toml"


def scene_data(path=TOY, **scene):
    with open(path, "rb") as f:
        d = tomllib.load(f)
    d["scene"].update(scene)
    return d


def value(scene, key):
    node = scene
    for part in key.split("."):
        node = getattr(node, part)
    return node


@pytest.mark.parametrize("name", list(PRESETS))
def test_preset_sets_its_keys(name):
    d = scene_data(fidelity=name)
    for table in ("fluid", "structure"):         # leave every preset key to the preset
        for k in [k for k in PRESETS[name] if k.startswith(table + ".")]:
            node = d
            *head, last = k.split(".")
            for part in head:
                node = node.get(part, {})
            node.pop(last, None)
    s = parse_scene(d)
    for key, v in PRESETS[name].items():
        assert value(s, key) == v, key
    assert s.fidelity_record.set == PRESETS[name] and s.fidelity_record.kept == {}


def test_draft_differs_from_the_defaults_and_standard_is_them():
    d = scene_data()
    d["fluid"].pop("laplacian", None)
    plain = parse_scene(d)
    std = parse_scene({**d, "scene": {**d["scene"], "fidelity": "standard"}})
    draft = parse_scene({**d, "scene": {**d["scene"], "fidelity": "draft"}})
    assert plain.fidelity_record is None
    for key in PRESETS["standard"]:
        assert value(std, key) == value(plain, key), key
    assert draft.fluid.pressure_solver.tolerance > plain.fluid.pressure_solver.tolerance
    assert draft.fluid.laplacian == "morris" != plain.fluid.laplacian


def test_scene_key_wins_and_the_resolved_config_says_so(tmp_path):
    d = scene_data(fidelity="draft")
    d["fluid"]["h_over_dx"] = 1.3
    d["fluid"].setdefault("pressure_solver", {})["tolerance"] = 1e-7
    s = parse_scene(d)
    assert s.fluid.h_over_dx == 1.3 and s.fluid.pressure_solver.tolerance == 1e-7
    assert s.fluid.laplacian == "morris"                       # set by the preset
    assert s.fidelity_record.kept["fluid.h_over_dx"] == (1.5, 1.3)
    assert "fluid.h_over_dx" not in s.fidelity_record.set
    text = dumps_toml(resolved_dict(s))
    assert "# fidelity 'draft': the scene's fluid.h_over_dx = 1.3 overrides the preset's 1.5" \
        in text
    assert "# fidelity 'draft': the scene's fluid.pressure_solver.tolerance = 1e-07 overrides " \
           "the preset's 0.0001" in text
    assert "# fidelity 'draft' set: fluid.laplacian = 'morris'" in text
    again = parse_scene(tomllib.loads(text))        # the comments do not change the scene
    assert again == s


def test_set_on_the_command_line_counts_as_the_scene(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(dumps_toml(scene_data(FLUID_ONLY)))
    s = load_scene(p, overrides=["scene.fidelity=reference",
                                 "fluid.pressure_solver.tolerance=1e-5"])
    assert s.fluid.pressure_solver.tolerance == 1e-5
    assert s.fidelity_record.kept["fluid.pressure_solver.tolerance"] == (1e-8, 1e-5)


def test_preset_adds_no_process():
    s = parse_scene(scene_data(FLUID_ONLY, fidelity="draft"))
    assert s.structure is None and s.participants == ("fluid",)
    assert not any(k.startswith("structure.") for k in s.fidelity_record.set)


def test_unknown_preset_names_the_valid_ones():
    with pytest.raises(ConfigError, match=r"scene.fidelity: 'fast' is not a preset; choose one "
                                          r"of \['draft', 'standard', 'reference'\]"):
        parse_scene(scene_data(fidelity="fast"))
