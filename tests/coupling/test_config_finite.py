"""Scene validation of non-finite numbers, the scene name and pressure-probe points."""
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from coupling.config import describe_all, load_scene, parse_scene
from coupling.schema import ConfigError

ROOT = Path(__file__).resolve().parents[2]
HYDRO = ROOT / "configs/hydrostatic_2d.toml"


def hydro():
    with open(HYDRO, "rb") as f:
        return tomllib.load(f)


def bad(d, *fragments):
    with pytest.raises(ConfigError) as err:
        parse_scene(d)
    msg = str(err.value)
    for frag in fragments:
        assert frag in msg, f"{frag!r} not in {msg!r}"


INF = float("inf")

NON_FINITE = [
    # (table, key, value, key path in the message)
    ("scene", "end_time", INF, "scene.end_time:"),
    ("scene", "gravity", [0.0, -INF], "scene.gravity[1]:"),
    ("output", "interval", INF, "output.interval:"),
    ("transport", "step_timeout", INF, "transport.step_timeout:"),
    ("transport", "handshake_timeout", INF, "transport.handshake_timeout:"),
    ("transport", "first_steps_timeout", INF, "transport.first_steps_timeout:"),
    ("fluid", "rho0", INF, "fluid.rho0:"),
    ("fluid", "nu", INF, "fluid.nu:"),
    ("fluid", "dx", INF, "fluid.dx:"),
    ("fluid", "dx", float("nan"), "fluid.dx:"),
]


@pytest.mark.parametrize("table,key,value,path", NON_FINITE,
                         ids=[f"{t}.{k}={v}" for t, k, v, _ in NON_FINITE])
def test_non_finite_number_is_rejected(table, key, value, path):
    d = hydro()
    d.setdefault(table, {})[key] = value
    bad(d, path, "must be a finite number")


def test_non_finite_vector_element_names_its_index():
    d = hydro()
    d["fluid"]["tank"]["upper"] = [INF, 0.4]
    bad(d, "fluid.tank.upper[0]:", "inf", "must be a finite number")
    d = hydro()
    d["fluid"]["blocks"][0]["velocity"] = [INF, 0.0]
    bad(d, "fluid.blocks[0].velocity[0]:", "must be a finite number")
    d = hydro()
    d["output"]["monitors"][0]["point"] = [0.1, float("nan")]
    bad(d, "output.monitors[0].point[1]:", "nan", "must be a finite number")


def test_end_time_override_inf_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match=r"scene\.end_time: inf .*finite number"):
        load_scene(HYDRO, end_time=INF)
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(HYDRO), "--end-time", "inf",
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.startswith("config error: scene.end_time:") and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("name", ["", "-x", ".hidden", "x*", "p$q#", "a/b", "my scene"])
def test_unsafe_scene_name_is_rejected(name):
    d = hydro()
    d["scene"]["name"] = name
    bad(d, "scene.name:", repr(name), "letters, digits, '_', '-' and '.'",
        "not starting with '-' or '.'")


def test_safe_scene_names_and_the_rule_in_describe():
    for name in ("hydrostatic_2d", "run-1.b", "A9", "_x"):
        d = hydro()
        d["scene"]["name"] = name
        assert parse_scene(d).scene.name == name
    line = next(s for s in describe_all().splitlines() if "scene.name" in s)
    assert "not starting with '-' or '.'" in line


def test_pressure_probe_outside_the_tank_is_rejected():
    d = hydro()
    d["output"]["monitors"][0]["point"] = [5.0, 5.0]
    bad(d, "output.monitors[0].point:", "[5.0, 5.0]", "[[0.0, 0.0], [0.2, 0.4]]")
    d = hydro()
    d["output"]["monitors"][0]["point"] = [0.2, 0.0]  # on the tank boundary
    assert parse_scene(d).output.monitors[0].point == (0.2, 0.0)


def test_pressure_probe_without_a_tank_is_not_checked():
    d = hydro()
    del d["fluid"]["tank"]
    d["fluid"]["walls"] = [{"points": [[0.0, 0.4], [0.0, 0.0], [0.2, 0.0], [0.2, 0.4]]}]
    d["output"]["monitors"][0]["point"] = [5.0, 5.0]
    assert parse_scene(d).output.monitors[0].point == (5.0, 5.0)


def test_the_run_takes_the_whole_steps_that_reach_end_time():
    d = hydro()
    d["scene"].update(end_time=0.1, dt=0.0029)        # 34.5 steps: 35, to 0.1015 s
    assert parse_scene(d).n_steps == 35
    d["scene"].update(end_time=0.3, dt=0.001)         # 0.3 / 0.001 = 299.99999999999994
    assert parse_scene(d).n_steps == 300
