"""[structure.contact] through the scene loader: the true shorthand, the table, bad input
refused before any process starts (key and allowed range), the coupled walls."""
import tomllib
from pathlib import Path

import numpy as np
import pytest

from coupling.adapters.structure import contact_walls
from coupling.config import dumps_toml, parse_scene, resolved_dict
from coupling.schema import ConfigError

ROOT = Path(__file__).resolve().parents[2]
AIR = ROOT / "configs/cantilever_free_vibration_air.toml"      # 2D column, structure only
QUICK = ROOT / "configs/quickstart.toml"                        # 2D plate in a tank, coupled


def scene(path=AIR, **contact):
    with open(path, "rb") as f:
        d = tomllib.load(f)
    if contact:
        d["structure"]["contact"] = contact.get("table", contact)
    return d


def bad(d, *fragments):
    with pytest.raises(ConfigError) as err:
        parse_scene(d)
    for frag in fragments:
        assert frag in str(err.value), f"{frag!r} not in {str(err.value)!r}"


def test_contact_true_takes_the_defaults_and_false_is_off():
    d = scene(QUICK)
    d["structure"]["contact"] = True
    c = parse_scene(d).structure.contact
    assert (c.restitution, c.friction, c.spacing, c.stiffness) == (0.5, 0.3, None, None)
    d["structure"]["contact"] = False
    assert parse_scene(d).structure.contact is None


def test_table_parses_and_round_trips_through_the_resolved_toml():
    d = scene(table={"spacing": 0.01, "restitution": 0.7, "friction": 0.5,
                     "planes": [{"point": [0.0, -0.1], "normal": [0.0, 1.0]}]})
    s = parse_scene(d)
    assert s.structure.contact.planes[0].normal == (0.0, 1.0)
    again = parse_scene(tomllib.loads(dumps_toml(resolved_dict(s))))
    assert again.structure.contact == s.structure.contact


@pytest.mark.parametrize("key, value, fragment", [
    ("restitution", 0.05, "structure.contact.restitution: value 0.05 out of range; allowed: "
                          ">= 0.14 and <= 1.0"),
    ("restitution", 1.5, "<= 1.0"),
    ("friction", -0.1, "structure.contact.friction: value -0.1 out of range; allowed: >= 0.0"),
    ("max_penetration", 0.0, "structure.contact.max_penetration: value 0.0 out of range"),
    ("spacing", -1.0, "structure.contact.spacing: value -1.0 out of range; allowed: > 0.0"),
    ("stiffness", 1e12, "structure.contact.stiffness: 1e+12 N/m needs structure.dt <= "),
    ("spacing", 0.2, "structure.contact.spacing: 0.2 m: structure.members: member 1 "),
    ("planes", [{"point": [0.0, 0.0], "normal": [0.0, 0.0]}],
     "structure.contact.planes[0].normal: must not be the zero vector"),
])
def test_bad_contact_input_is_refused_by_the_loader(key, value, fragment):
    table = {"spacing": 0.01, key: value}
    bad(scene(table=table), fragment)


def test_light_member_is_refused():
    d = scene(table={"spacing": 0.01})
    d["structure"]["materials"][0]["rho"] = 5.0
    bad(d, "structure.members[0].material: member 1 has density 5 kg/m^3; contact needs >= 10")


def test_coupled_walls_are_the_tank_box_open_top_and_the_polygons():
    s = parse_scene(scene(QUICK))
    w = contact_walls(s)
    lo, hi = s.fluid.tank.lower, s.fluid.tank.upper
    assert w.plane_point.shape == (3, 3)                    # 2D box, open top: 3 planes
    assert np.allclose(w.plane_normal[:, :2], [[1, 0], [-1, 0], [0, 1]])
    assert np.allclose(w.plane_point[:, :2], [lo, hi, lo])
