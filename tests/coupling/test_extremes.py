"""Stability at the extremes (issue 26 item 3): each case either runs within a stated bound or
is refused before the run with a message naming the cause.  Coarse and fast; the cases that
need longer (density-ratio and stiffness sweeps, 10^4 still-water steps) are in
benchmarks/extremes.py, whose measured table is quoted here where a bound comes from it.

* fixed dt: a scene dt above each a-priori limit (viscous, gravity, advective, the members'
  contact limit; fluid_solver/timestep.py) is refused by the loader with a message naming
  ``scene.dt`` and the limit; the largest accepted dt (just under the members' limit) runs the
  coupled hydrostatic beam stably;
* spacing: a member thinner than half the spacing (or shorter than it) is refused with the
  largest spacing that works, and that spacing is accepted;
* HHT alpha: -1/3 and 0 are accepted, just outside refused; the large-deflection cantilever
  (tip rotation past 60 degrees) at both ends runs with its energy bounded by the work of the
  load;
* density ratio: a free box at rho_s / rho_w = 0.1 floats stably through launch.py; a wet
  member below 0.1 is warned of before the run (the added-mass regime), and a post at 0.03
  stops within its first steps naming the solid particle, the step and the cause;
* adaptive dt through a dam-break wall impact: no particle through a wall, peak pressure
  bounded.
"""
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

from coupling.config import dumps_toml, parse_scene
from coupling.schema import ConfigError

ROOT = Path(__file__).resolve().parents[2]
BEAM = ROOT / "configs/hydrostatic_bending_beam_2d.toml"       # paper case 1, 2D
CANTILEVER = ROOT / "configs/cantilever_large_deflection.toml"  # Mattiasson, structure only
BOX = Path(__file__).parent / "scenes" / "floating_box_2d.toml"
G = 9.81


def load(path):
    return tomllib.loads(Path(path).read_text())


def coarse_beam(dx=0.02):
    """Case 1 at dx = 0.02 m (150 water particles, a member 3 layers wide)."""
    d = load(BEAM)
    d["fluid"]["dx"] = dx
    return d


def refused(d, *fragments):
    """parse_scene(d) raises a ConfigError whose message contains every fragment."""
    with pytest.raises(ConfigError) as err:
        parse_scene(d)
    msg = str(err.value)
    for frag in fragments:
        assert frag in msg, f"{frag!r} not in {msg!r}"
    return msg


def run(tmp, data, *, timeout=600):
    """Run ``data`` through launch.py; (return code, output, monitors or None)."""
    path = tmp / f"{data['scene']['name']}.toml"
    path.write_text(dumps_toml(data))
    out = tmp / "out"
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(path), "--out", str(out),
                        "--quiet"], capture_output=True, text=True, timeout=timeout)
    mon = None
    if (out / "results.h5").exists():
        with h5py.File(out / "results.h5") as f:
            if "monitors" in f:
                mon = {k: f["monitors"][k][()] for k in f["monitors"]}
    return r.returncode, r.stdout + r.stderr, mon


# ---- fixed dt at and above the a-priori limits (refused before the run) ---------------------

H_BEAM = 0.03                      # h = 1.5 dx at dx = 0.02 m
DEPTH = 0.2                        # water depth of case 1 = the fluid height of the bounds
LIMITS = {
    # name: (limit [s] from METHOD.md section 1 / timestep.py, what in the message, edit)
    "viscous": (0.125 * H_BEAM ** 2 / 0.1, "viscous limit", {"nu": 0.1}),
    "gravity": (0.25 * math.sqrt(H_BEAM / G), "gravity limit", {"cfl": 1.0}),
    "advective": (2.5 * 0.2 * H_BEAM / math.sqrt(2 * G * DEPTH), "advective limit", {}),
    "members": (0.02 * math.sqrt(0.05 / (G * DEPTH)), "members' contact limit", {}),
}


def dt_scene(name, dt):
    lim, _, edit = LIMITS[name]
    d = coarse_beam()
    d["fluid"].update(edit)
    if name != "members":
        del d["structure"]                      # fluid only: the members' limit is the lowest
        d["output"]["monitors"] = [m for m in d["output"]["monitors"]
                                   if m["kind"] == "max_speed"]
        d.pop("coupling")
    d["scene"]["dt"] = dt
    return d


@pytest.mark.parametrize("name", sorted(LIMITS))
def test_a_fixed_dt_above_a_limit_is_refused_naming_scene_dt_and_the_limit(name):
    lim, what, _ = LIMITS[name]
    refused(dt_scene(name, 1.02 * lim), "scene.dt", what, f"{lim:.4g} s")
    parse_scene(dt_scene(name, 0.98 * lim))      # just under it: accepted


def test_a_fixed_dt_just_under_the_members_limit_runs_the_coupled_beam_stably(tmp_path):
    """dt = 0.98 x the members' contact limit (3.13 ms, 6 x the paper's dt) for 0.3 s: no
    fluid inside the member, speeds bounded, the tip near its linear static deflection."""
    lim = LIMITS["members"][0]
    d = coarse_beam()
    d["scene"].update(dt=0.98 * lim, end_time=0.3)
    d["structure"]["loads"][0]["duration"] = 0.15
    d["output"]["monitors"] += [{"name": "inside", "kind": "fluid_inside_members"}]
    code, log, m = run(tmp_path, d)
    assert code == 0, log
    assert np.all(np.isfinite(m["tip_ux"])) and m["inside"].max() == 0
    assert m["max_speed"].max() < 1.0                   # still water, a bending post
    # EI = 7.93e7 x 0.05^3 / 12, P L^3 / 3 EI = 0.0229 m (0.15 L); water adds no static load
    static = 16500.0 * 0.15 ** 3 / (3 * 7.93e7 * 0.05 ** 3 / 12)
    assert m["tip_ux"][-1] == pytest.approx(static, rel=0.3)


# ---- spacing against member size ------------------------------------------------------------

def test_a_member_thinner_than_half_the_spacing_is_refused_with_the_spacing_that_works():
    d = coarse_beam(dx=0.05)
    d["structure"]["sections"][0]["width"] = 0.0125      # < dx / 2
    msg = refused(d, "structure.members", "fluid.dx <= 0.025 m")
    assert "width_y" in msg
    d["fluid"]["dx"] = 0.025                             # the spacing it names: accepted
    parse_scene(d)


def test_a_member_shorter_than_the_spacing_is_refused_with_the_spacing_that_works():
    d = coarse_beam(dx=0.02)
    d["structure"]["nodes"][1]["x"] = [0.15, 0.015]
    refused(d, "length 0.015 m", "fluid.dx <= 0.015 m")


def test_one_layer_member_is_accepted_with_a_warning_naming_the_spacing():
    """dx = 0.07 m against a 5 cm member: one layer (floor(0.05 / 0.07 + 1/2) = 1), valid but
    short of the kernel's support: a warning with the spacing that fills it."""
    d = coarse_beam(dx=0.07)
    d["fluid"]["tank"]["upper"] = [0.35, 0.35]
    d["fluid"]["blocks"][0]["upper"] = [0.35, 0.21]
    d["structure"]["nodes"][0]["x"] = [0.175, 0.0]
    d["structure"]["nodes"][1]["x"] = [0.175, 0.14]
    d["scene"]["dt"] = 2e-4
    warn = " ".join(parse_scene(d).warnings())
    assert "1 particle layer thick" in warn and "fluid.dx <=" in warn


# ---- HHT alpha and large rotations ----------------------------------------------------------

@pytest.mark.parametrize("alpha", [-1.0 / 3.0, 0.0])
def test_hht_alpha_at_its_bounds_is_accepted(alpha):
    d = coarse_beam()
    d["structure"]["hht_alpha"] = alpha
    parse_scene(d)


@pytest.mark.parametrize("alpha", [-0.34, 0.01])
def test_hht_alpha_outside_its_bounds_is_refused(alpha):
    d = coarse_beam()
    d["structure"]["hht_alpha"] = alpha
    refused(d, "structure.hht_alpha")


@pytest.mark.parametrize("alpha", [-1.0 / 3.0, 0.0])
def test_large_rotation_cantilever_at_hht_bounds_is_stable(tmp_path, alpha):
    """Mattiasson's cantilever at P L^2 / EI = 5 (tip rotation 76 deg past 60): with
    alpha = 0 (no numerical damping) and -1/3 the run ends near the static tip (w / L =
    0.7138 within 2 %) and the strain energy stays below the work of the load, P w."""
    d = load(CANTILEVER)
    d["structure"]["hht_alpha"] = alpha
    d["scene"]["end_time"] = 2.5
    d["output"]["interval"] = 0.05
    d["output"]["monitors"] += [{"name": "tip_rz", "kind": "node_displacement", "node": 2,
                                 "dof": "rz"},
                                {"name": "U", "kind": "strain_energy"}]
    code, log, m = run(tmp_path, d)
    assert code == 0, log
    w = -m["tip_uy"]
    assert np.all(np.isfinite(w)) and np.all(np.isfinite(m["tip_ux"]))
    assert w[-1] == pytest.approx(0.71379, rel=0.02)
    assert -m["tip_ux"][-1] == pytest.approx(0.38763, rel=0.03)
    assert w.max() < 0.71379 * 1.05                     # no overshoot past the static tip
    assert np.abs(m["tip_rz"]).max() > math.radians(60.0)
    P = 833.3333333
    assert np.all(np.isfinite(m["U"])) and m["U"].max() <= P * w.max()   # energy bounded


# ---- density ratio: the light and the heavy end, through launch.py ---------------------------

def test_a_free_box_ten_times_lighter_than_water_floats_stably(tmp_path):
    """rho_s / rho_w = 0.1, set at its Archimedes draft (5 mm): the explicit PMS exchange holds
    it (benchmarks/extremes.py: over 0.25 s its centre heaves +-0.7 mm about 1.5 mm above the
    start, vmax 0.12 m/s); here 0.15 s: within 4 mm of the start, level, dry, finite."""
    d = load(BOX)
    d["scene"].update(name="box_light", end_time=0.15)
    d["structure"]["materials"][0]["rho"] = 100.0
    yc = 0.2 + 0.05 / 2 - 0.1 * 0.05
    for node in d["structure"]["nodes"]:
        node["x"][1] = yc
    d["output"]["monitors"].append({"name": "vmax", "kind": "max_speed"})
    code, log, m = run(tmp_path, d)
    assert code == 0, log
    assert np.all(np.isfinite(m["y"])) and np.all(np.isfinite(m["vmax"]))
    assert np.abs(m["y"] - yc).max() < 0.004
    assert np.abs(m["tilt_uy"] - m["left_uy"]).max() < 0.1 * np.radians(1.0)   # < 1 deg
    assert m["inside"].max() == 0 and m["vmax"].max() < 0.5


def test_a_member_lighter_than_a_tenth_of_the_water_is_warned_of():
    d = coarse_beam()
    d["structure"]["materials"][0]["rho"] = 100.0                  # 0.1: measured stable
    assert not any("added-mass" in w for w in parse_scene(d).warnings())
    d["structure"]["materials"][0]["rho"] = 50.0
    warn = [w for w in parse_scene(d).warnings() if "added-mass" in w]
    assert len(warn) == 1 and warn[0].startswith("structure.materials[0].rho: 'soft' is 0.05 x")


def test_a_post_thirty_times_lighter_than_water_stops_at_the_step_it_diverges(tmp_path):
    """rho_s / rho_w = 0.03, below the range the explicit exchange holds: the tip grows by
    about -5x per step (the added-mass signature, alternating sign) and the fluid refuses the
    structure's motion of more than h in one step within the first 20 steps, naming the
    particle, the step and the cause."""
    d = coarse_beam()
    d["scene"].update(name="post_light", end_time=0.02)
    d["structure"]["materials"][0]["rho"] = 30.0
    code, log, m = run(tmp_path, d)
    assert code != 0
    assert "FluidBlowUp" in log and "the structure's motion moves solid particle" in log
    assert "added-mass instability" in log
    assert len(m["time"]) < 20 and np.abs(m["tip_ux"]).max() > 1e-3   # early, after growth
    ms = m["max_speed"]                  # the failed step's row: nan, "not evaluated"
    assert np.all(np.isfinite(ms[:-1])) and np.isnan(ms[-1])


# ---- adaptive dt under a violent impact -----------------------------------------------------

def test_adaptive_dt_through_a_dam_break_wall_impact_keeps_every_particle_in(tmp_path):
    """The quickstart's column (0.25 x 0.3 m) without the plate, dx = 0.025 m, fluid.dt_mode =
    "adaptive" under a cap of 2e-3 s, to 0.6 s: the bore hits the far wall at ~0.35 s and runs up it.  No particle
    goes through a wall (particles_outside = 0) and the largest particle pressure stays below
    20 rho g H (measured 10.2 rho g H, one particle at the wall impact; the coupled dx = 0.01 m
    run with the plate peaks at 7.0 rho g H, benchmarks/extremes.py --case impact)."""
    d = load(ROOT / "configs/quickstart.toml")
    for key in ("structure", "coupling"):
        d.pop(key)
    d["scene"].update(name="impact_adaptive", end_time=0.6, dt=2e-3)   # dt: the steps' cap
    d["fluid"].update(dx=0.025, dt_mode="adaptive")
    d["output"]["monitors"] = [
        {"name": "outside", "kind": "particles_outside"},
        {"name": "pmax", "kind": "max_pressure"},
        {"name": "front", "kind": "surge_front"},
        {"name": "vmax", "kind": "max_speed"}]
    code, log, m = run(tmp_path, d)
    assert code == 0, log
    rgh = 1000.0 * G * 0.3
    assert m["front"].max() > 1.0 - 0.025                # it reached the far wall
    assert m["outside"].max() == 0
    assert np.all(np.isfinite(m["pmax"])) and m["pmax"].max() < 20 * rgh
    assert m["vmax"].max() < 2 * math.sqrt(2 * G * 0.3)  # bounded by twice the free fall from H
