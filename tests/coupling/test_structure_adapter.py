"""The structure adapter says once when an element leaves the small-strain range."""
import tomllib
from pathlib import Path

from coupling.adapters.structure import STRAIN_WARNING, StructureAdapter
from coupling.config import parse_scene

ROOT = Path(__file__).resolve().parents[2]


def _adapter(load):
    with open(ROOT / "configs/cantilever_large_deflection.toml", "rb") as f:
        d = tomllib.load(f)
    d["structure"]["loads"][0].update(value=load, duration=0.05)
    return StructureAdapter(parse_scene(d), None)      # structure only: no transport used


def test_a_large_strain_is_reported_once(capsys):
    a = _adapter(-8.3e7)            # ran 'ok' to an axial strain of 4.15
    for step in range(1, 6):
        a._advance(step, step * a.scene.dt)
    out = capsys.readouterr().out
    assert out.count("warning:") == 1, out
    assert f"(> {STRAIN_WARNING:g}): beyond the small strains" in out and "member 1" in out


def test_the_example_load_stays_in_the_small_strain_range(capsys):
    a = _adapter(-833.3333333)
    for step in range(1, 6):
        a._advance(step, step * a.scene.dt)
    assert "warning:" not in capsys.readouterr().out
