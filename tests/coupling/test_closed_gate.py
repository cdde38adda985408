"""Members that water cannot pass through (issue 24), run through launch.py.

* The closed gate (configs/closed_gate_2d.toml) to t = 0.2 s (400 steps; 10^4 steps:
  benchmarks/closed_gate.py): no fluid particle inside the gate (closer than dx / 2 to a solid
  particle) at any step, none beyond its dry face, and none reported by the fluid process.
  The mid-span deflection matches the clamped-clamped Timoshenko beam under the hydrostatic
  triangle load within 3 %: with fluid.surface_pressure = 'extrapolated' the dry face holds
  p = 0 half a spacing outside its particles (with p = 0 at their centres the PPE's drop across
  the 4 layers spanned 3 dx instead of 4 and eq 30 loaded the gate 20-25 % high, +19 %).
* The quickstart impact to t = 0.3 s (the bore hits the plate at 0.2-0.26 s): no fluid
  particle inside the plate at any step.
"""
import csv
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from coupling.config import dumps_toml

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
from closed_gate import DRY_FACE, expected_mid_deflection  # noqa: E402


def _launch(tmp, data, end_time):
    path = tmp / f"{data['scene']['name']}.toml"
    path.write_text(dumps_toml(data))
    out = tmp / "out"
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(path), "--out", str(out),
                        "--end-time", repr(end_time), "--quiet"], capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "ok"
    with open(out / "monitors.csv") as fh:
        rows = list(csv.reader(fh))
    names = [h.split(" [")[0] for h in rows[0]]
    cols = {n: np.array([float(row[k]) for row in rows[1:]]) for k, n in enumerate(names)}
    return cols, summary, r.stdout + r.stderr


@pytest.fixture(scope="module")
def gate(tmp_path_factory):
    data = tomllib.loads((ROOT / "configs/closed_gate_2d.toml").read_text())
    data["output"]["monitors"] += [{"name": "water_fx", "kind": "fluid_force", "dof": "ux"},
                                   {"name": "shear", "kind": "base_shear", "dof": "ux"},
                                   {"name": "r_top", "kind": "support_reaction", "node": 3,
                                    "dof": "ux"}]
    return data, _launch(tmp_path_factory.mktemp("gate"), data, 0.2)


def test_no_fluid_enters_or_crosses_the_closed_gate(gate):
    _, (cols, summary, log) = gate
    assert len(cols["time"]) == 400
    assert cols["inside"].max() == 0.0 and cols["penetration"].max() == 0.0
    assert cols["front"].max() < DRY_FACE - 0.02        # the water stays at the wet face
    rep = summary["reports"]["fluid_apply_1_5"]
    assert rep["fluid_inside_members_max"] == 0 and rep["member_penetration_max"] == 0.0
    assert "fluid particles inside member" not in log


def test_gate_deflection_matches_the_timoshenko_beam(gate):
    data, (cols, _, _) = gate
    t = cols["time"]
    settled = cols["mid_ux"][t > 0.15].mean()
    exact = expected_mid_deflection(data)
    print(f"closed gate mid-span deflection {settled:.6g} m, Timoshenko {exact:.6g} m, "
          f"{settled / exact - 1:+.2%}")
    assert settled == pytest.approx(exact, rel=0.03)


def test_gate_loads_and_reactions_balance_the_hydrostatic_thrust(gate):
    """The engineer's monitors: the fluid force on the gate is the hydrostatic thrust
    rho g H^2 / 2 per metre of depth within 5 % (measured -4.0 % at dx = H/30: the pressure
    forces of eq 30 on the solid particles sum to the thrust of a column 0.6 dx lower), and once the gate has settled the supports
    carry it (base shear = fluid force within 1 %; each support takes part of it)."""
    data, (cols, _, _) = gate
    t = cols["time"] > 0.15
    H = data["fluid"]["blocks"][0]["upper"][1]
    thrust = data["fluid"]["rho0"] * 9.81 * H ** 2 / 2
    fx, shear = cols["water_fx"][t].mean(), cols["shear"][t].mean()
    print(f"closed gate fluid force {fx:.5g} N/m, thrust {thrust:.5g}, base shear {shear:.5g}")
    assert fx == pytest.approx(thrust, rel=0.05)
    assert shear == pytest.approx(fx, rel=0.01)
    assert 0.0 < -cols["r_top"][t].mean() < fx


def test_no_fluid_inside_the_quickstart_plate_during_the_impact(tmp_path):
    data = tomllib.loads((ROOT / "configs/quickstart.toml").read_text())
    data["output"]["monitors"] += [{"name": "inside", "kind": "fluid_inside_members"},
                                   {"name": "depth", "kind": "member_penetration"}]
    cols, summary, log = _launch(tmp_path, data, 0.3)
    assert cols["time"][-1] == pytest.approx(0.3)
    assert cols["surge_front"].max() > 0.585   # the bore reached the plate (wet face x = 0.59)
    assert cols["inside"].max() == 0.0, cols["time"][cols["inside"] > 0]
    assert "fluid particles inside member" not in log
