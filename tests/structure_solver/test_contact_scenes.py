"""The structure-only contact scenes of configs/ through launch.py, with the body and contact
monitors (issue 25): the drop rebounds to e^2 h0, the slide stops at v^2 / (2 mu g) under a
friction force mu m g, and the debris thrown at the post keeps its speed until the impact
(Rayleigh's a0 M term does not brake a free body), whose contact impulse equals the block's
momentum change."""
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
G = 9.81


def run(tmp_path, scene, end_time):
    out = tmp_path / scene
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(ROOT / "configs" /
                                                                      f"{scene}.toml"),
                        "--out", str(out), "--end-time", repr(end_time), "--quiet"],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    with h5py.File(out / "results.h5") as f:
        return {k: f["monitors"][k][()] for k in f["monitors"]}


def test_drop_rebounds_to_the_restitution_height(tmp_path):
    m = run(tmp_path, "contact_drop_2d", 0.2)
    t, y = m["time"], m["height"]
    rest = 0.05                                   # the block's centre resting on the floor
    first = np.argmax(m["floor_force"] > 0)       # first touch at t = sqrt(2 h0 / g) = 0.10 s
    assert t[first] == pytest.approx(np.sqrt(2 * 0.05 / G), abs=2e-3)
    after = first + np.argmax(m["floor_force"][first:] == 0)      # lift-off
    h1 = y[after:].max() - rest
    assert h1 == pytest.approx(0.5 ** 2 * 0.05, rel=0.05)


def test_slide_stops_at_the_coulomb_distance(tmp_path):
    m = run(tmp_path, "contact_slide_2d", 0.4)
    mass = 600.0 * 0.2 * 0.1
    exact = 1.0 / (2 * 0.3 * G)
    assert m["x"][-1] - m["x"][0] == pytest.approx(exact, rel=0.03)
    sliding = (m["vx"] > 0.1) & (m["time"] > 0.02)
    assert m["friction"][sliding].mean() == pytest.approx(-0.3 * mass * G, rel=0.02)
    assert abs(m["vx"][-1]) < 1e-3


def test_debris_impact_impulse_equals_the_momentum_change(tmp_path):
    m = run(tmp_path, "contact_debris_column_2d", 0.15)
    t, vx, fx = m["time"], m["debris_vx"], m["impact_fx"]
    hit = np.flatnonzero(fx != 0.0)
    assert hit.size, "the block never touched the post"
    before, after = hit[0] - 1, hit[-1] + 1
    assert np.all(np.abs(vx[:before + 1] - 3.0) < 1e-9)    # undamped flight in air
    dt = t[1] - t[0]
    mass = 700.0 * 0.1 * 0.05
    impulse = fx[hit].sum() * dt                 # the force held over each step
    assert impulse == pytest.approx(mass * (vx[after] - vx[before]), rel=0.02)
    assert vx[after] < 0.0                       # it bounced back off the post
    assert np.abs(m["base_shear"]).max() > 0.1 * np.abs(fx).max()
