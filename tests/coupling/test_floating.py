"""Free bodies in water (issue 25), through launch.py: a timber box floats at its Archimedes
draft, a denser box sinks to the floor.

* Floating (tests/coupling/scenes/floating_box_2d.toml, rho_s / rho_w = 0.5, dx = H / 5 of
  the box): set at the draft 0.025 m, its centre heaves by +-2.5 mm (the start transient,
  radiated away slowly) about a mean within 5 % of the draft (measured -0.9 % over
  0.1-0.5 s; 1.0 s at dx = 5 mm from half the draft settles +5 %); it stays level, no water
  enters it.  PMS holds this light body (density ratio 0.5) without sub-iterations.
* Sinking (the same box at rho 2000, set at mid-depth, contact on with the tank's walls): it
  sinks, stops at the floor and stays.  It comes to rest on one layer of water particles
  (the bottom solid particles 1.05 dx above the floor: a fluid particle dx/2 from the wall
  plus the member collision distance 0.55 dx), which the incompressible PPE does not
  squeeze out; so the floor's contact never engages and the water film carries the
  submerged weight.  The test states that limit rather than hiding it.
"""
import subprocess
import sys
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

from coupling.config import dumps_toml

ROOT = Path(__file__).resolve().parents[2]
SCENE = Path(__file__).parent / "scenes" / "floating_box_2d.toml"
H, RHO = 0.05, 500.0          # box height (in-plane section width) and density
DX = 0.01


def _run(tmp, data):
    path = tmp / f"{data['scene']['name']}.toml"
    path.write_text(dumps_toml(data))
    out = tmp / "out"
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(path), "--out", str(out),
                        "--quiet"], capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, r.stdout + r.stderr
    with h5py.File(out / "results.h5") as f:
        return {k: f["monitors"][k][()] for k in f["monitors"]}


def test_a_light_box_floats_at_its_archimedes_draft(tmp_path):
    m = _run(tmp_path, tomllib.loads(SCENE.read_text()))
    t = m["time"]
    surface = 0.2                      # the displaced water was taken out at the start
    draft = surface - (m["y"] - H / 2)
    mean = draft[t > 0.1].mean()
    print(f"floating box: mean draft {mean:.5f} m, Archimedes {RHO / 1000 * H:.5f} m")
    assert mean == pytest.approx(RHO / 1000.0 * H, rel=0.05)
    assert np.abs(m["tilt_uy"] - m["left_uy"]).max() < 0.1 * np.radians(1.0)   # level
    assert m["inside"].max() == 0
    assert np.all(np.isfinite(m["y"]))


def test_a_dense_box_sinks_and_rests_at_the_floor(tmp_path):
    data = tomllib.loads(SCENE.read_text())
    data["scene"].update(name="sinking_box_2d", end_time=0.6)
    data["structure"]["materials"][0]["rho"] = 2000.0
    data["structure"]["contact"] = {"restitution": 0.3, "friction": 0.3}
    data["structure"]["dt"] = 5e-5
    for node in data["structure"]["nodes"]:
        node["x"][1] = 0.1
    data["output"]["monitors"].append({"name": "floor", "kind": "contact_force",
                                       "body": "box", "dof": "uy"})
    m = _run(tmp_path, data)
    t, y = m["time"], m["y"]
    bottom = y - (H / 2 - DX / 2)               # the lowest solid particles' centres
    rest = t > 0.45
    assert y[0] - y[-1] > 0.06                  # it sank 7 cm
    assert np.ptp(y[rest]) < 0.4 * DX           # and stays (measured 0.32 dx over 0.15 s)
    assert bottom[rest].mean() == pytest.approx(1.05 * DX, abs=0.3 * DX)   # on the film
    assert np.all(m["floor"] == 0.0)            # the limit stated in the module docstring
    assert m["inside"].max() == 0 and np.all(np.isfinite(y))
