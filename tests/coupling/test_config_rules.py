"""Scene validation rules through the loader (parse_scene / load_scene, as launch.py): non-finite
numbers, the scene name, pressure-probe points, the step count; the [structure] table: the
beam solver's own checks (mechanisms, damping, solver name, unsupported options) run by the
loader, duplicate names, load tables, the subsets bound, member sections inside the tank and
node monitors in 2D."""
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from coupling.config import describe_all, dumps_toml, load_scene, parse_scene
from coupling.schema import ConfigError

ROOT = Path(__file__).resolve().parents[2]
HYDRO = ROOT / "configs/hydrostatic_2d.toml"                    # 2D still water, fluid only
AIR = ROOT / "configs/cantilever_free_vibration_air.toml"      # 2D column, structure only
QUICK = ROOT / "configs/quickstart.toml"                        # 2D plate in a tank, coupled


def scene(path=AIR):
    with open(path, "rb") as f:
        return tomllib.load(f)


def bad(d, *fragments):
    """parse_scene(d) raises a one-line ConfigError containing every fragment."""
    with pytest.raises(ConfigError) as err:
        parse_scene(d)
    msg = str(err.value)
    assert "\n" not in msg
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
    d = scene(HYDRO)
    d.setdefault(table, {})[key] = value
    bad(d, path, "must be a finite number")


def test_non_finite_vector_element_names_its_index():
    d = scene(HYDRO)
    d["fluid"]["tank"]["upper"] = [INF, 0.4]
    bad(d, "fluid.tank.upper[0]:", "inf", "must be a finite number")
    d = scene(HYDRO)
    d["fluid"]["blocks"][0]["velocity"] = [INF, 0.0]
    bad(d, "fluid.blocks[0].velocity[0]:", "must be a finite number")
    d = scene(HYDRO)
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
    d = scene(HYDRO)
    d["scene"]["name"] = name
    bad(d, "scene.name:", repr(name), "letters, digits, '_', '-' and '.'",
        "not starting with '-' or '.'")


def test_safe_scene_names_and_the_rule_in_describe():
    for name in ("hydrostatic_2d", "run-1.b", "A9", "_x"):
        d = scene(HYDRO)
        d["scene"]["name"] = name
        assert parse_scene(d).scene.name == name
    line = next(s for s in describe_all().splitlines() if "scene.name" in s)
    assert "not starting with '-' or '.'" in line


def test_pressure_probe_outside_the_tank_is_rejected():
    d = scene(HYDRO)
    d["output"]["monitors"][0]["point"] = [5.0, 5.0]
    bad(d, "output.monitors[0].point:", "[5.0, 5.0]", "[[0.0, 0.0], [0.2, 0.4]]")
    d = scene(HYDRO)
    d["output"]["monitors"][0]["point"] = [0.2, 0.0]  # on the tank boundary
    assert parse_scene(d).output.monitors[0].point == (0.2, 0.0)


def test_pressure_probe_without_a_tank_is_not_checked():
    d = scene(HYDRO)
    del d["fluid"]["tank"]
    d["fluid"]["walls"] = [{"points": [[0.0, 0.4], [0.0, 0.0], [0.2, 0.0], [0.2, 0.4]]}]
    d["output"]["monitors"][0]["point"] = [5.0, 5.0]
    assert parse_scene(d).output.monitors[0].point == (5.0, 5.0)


def test_the_run_takes_the_whole_steps_that_reach_end_time():
    d = scene(HYDRO)
    d["scene"].update(end_time=0.1, dt=0.0029)        # 34.5 steps: 35, to 0.1015 s
    assert parse_scene(d).n_steps == 35
    d["scene"].update(end_time=0.3, dt=0.001)         # 0.3 / 0.001 = 299.99999999999994
    assert parse_scene(d).n_steps == 300


def pinned(subsets):
    d = scene()
    d["structure"]["members"][0]["subsets"] = subsets
    d["structure"]["supports"][0]["fix"] = ["ux", "uy"]
    return d


@pytest.mark.parametrize("subsets", [6, 140])     # 140: 843 free DOFs, the sparse check
def test_mechanism_is_a_config_error_at_any_size(subsets):
    bad(pinned(subsets), "structure.supports: the frame is a mechanism", "node 2 ux")


def test_mechanism_stops_launch_before_any_process(tmp_path):
    p = tmp_path / "pin.toml"
    p.write_text(dumps_toml(pinned(140)))
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(p), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.startswith("config error: structure.supports: the frame is a mechanism")
    assert "Traceback" not in r.stderr + r.stdout and not (tmp_path / "o").exists()


def _edit(key, value, d=None):
    d = d or scene()
    node = d["structure"]
    *head, last = key.split(".")
    for k in head:
        node = node[int(k)] if isinstance(node, list) else node[k]
    node[int(last) if isinstance(node, list) else last] = value
    return d


def _floating_member():
    d = scene()
    s = d["structure"]
    s["nodes"] += [{"id": 3, "x": [1.0, 0.0]}, {"id": 4, "x": [1.0, 1.0]}]
    s["members"].append({**s["members"][0], "id": 2, "nodes": [3, 4]})
    return d


def _pinned_3d_torsion_free():
    d = scene()
    d["scene"]["dimension"], d["scene"]["gravity"] = 3, [0.0, 0.0, -9.81]
    s = d["structure"]
    s["nodes"][0]["x"], s["nodes"][1]["x"] = [0.0, 0.0, 0.0], [0.0, 0.0, 2.453]
    s["supports"] = [{"node": 1, "fix": ["ux", "uy", "uz"]}, {"node": 2, "fix": ["ux", "uy"]}]
    return d


SOLVER_CHECKS = [
    ("fix_rz", _edit("supports.0.fix", ["rz"]), ["structure.supports", "mechanism"]),
    ("fix_none", _edit("supports.0.fix", []), ["structure.supports", "mechanism"]),
    ("floating", _floating_member(), ["mechanism (3 free motion(s))", "node 3 ux"]),
    ("3d_torsion", _pinned_3d_torsion_free(), ["mechanism (1 free motion(s))", "node 1 rz"]),
    ("unused_node", _edit("nodes", scene()["structure"]["nodes"] + [{"id": 3, "x": [1.0, 0.0]}]),
     ["structure.nodes", "node(s) [3] are connected to no member"]),
    ("neg_ratio", _edit("damping.ratios", [-0.01, 0.0018]),
     ["structure.damping.ratios", "negative Rayleigh coefficient"]),
    ("equal_freq", _edit("damping.frequencies", [7.26, 7.26]),
     ["structure.damping.frequencies", "must differ"]),
    ("unknown", _edit("solver", "nosuch"),
     ["structure.solver: unknown beam solver 'nosuch'", "['asi_gauss', 'opensees']"]),
    ("no_class", _edit("solver", "structure_solver.model:Nope"),
     ["structure.solver", "'structure_solver.model:Nope' is not a BeamSolver subclass"]),
    ("no_module", _edit("solver", "nosuchpkg.mod:Cls"), ["structure.solver", "cannot import"]),
    ("contact", _edit("contact", True),
     ["structure.contact.spacing: required in a scene without [fluid]"]),
]


@pytest.mark.parametrize("d, fragments", [c[1:] for c in SOLVER_CHECKS],
                         ids=[c[0] for c in SOLVER_CHECKS])
def test_beam_solver_checks_run_before_any_process(d, fragments):
    bad(d, *fragments)


@pytest.mark.parametrize("key, value, fragment", [
    ("fracture", True, "structure.fracture: not supported by the opensees solver"),
    ("contact", True, "structure.contact: particle-based member contact is not run by the "
                      "'opensees' solver"),
    ("mass", "consistent", "structure.mass: the opensees solver supports 'lumped' only"),
])
def test_opensees_rejects_what_it_does_not_implement(key, value, fragment):
    pytest.importorskip("openseespy.opensees")
    d = _edit("solver", "opensees")
    d["structure"]["materials"][0]["fracture_strain"] = 0.1
    parse_scene(d)
    bad(_edit(key, value, d), fragment)


def test_contact_keys_are_described():
    lines = [x for x in describe_all().splitlines() if "structure.contact." in x]
    for key in ("spacing", "stiffness", "restitution", "friction", "max_penetration"):
        assert any(f"structure.contact.{key} = " in x for x in lines), key


@pytest.mark.parametrize("group, key", [("materials", "E"), ("sections", "width")])
def test_duplicate_material_or_section_name(group, key):
    d = scene()
    first = d["structure"][group][0]
    d["structure"][group].append({**first, key: 2 * first[key]})
    bad(d, f"structure.{group}[1].name: '{first['name']}' is already defined by {group}[0]")


@pytest.mark.parametrize("times, values, fragment", [
    ([0.1, 0.0], [1.0, 0.0], "must be strictly increasing; times[1] = 0.0 follows 0.1"),
    ([0.0, 0.0], [1.0, 0.0], "must be strictly increasing; times[1] = 0.0 follows 0.0"),
    ([0.0, 0.1], [1.0], "table needs equal-length times and values"),
])
def test_load_table_times(times, values, fragment):
    load = dict(time_function="table", times=times, values=values)
    d = _edit("loads.0", {**scene()["structure"]["loads"][0], **load})
    d["structure"]["loads"][0].pop("duration")
    bad(d, "structure.loads[0].times: " + fragment)
    d["structure"]["loads"][0].update(times=[0.0, 0.1], values=[1.0, 0.0])
    parse_scene(d)


def test_subsets_are_bounded_per_member_and_per_frame():
    bad(_edit("members.0.subsets", 1_000_000), "structure.members[0].subsets",
        "allowed: >= 1 and <= 5000")
    d = scene()
    s = d["structure"]
    s["members"] = [{**s["members"][0], "id": i, "subsets": 5000} for i in range(1, 7)]
    bad(d, "structure.members: the frame has 60000 elements", "at most 50000")
    assert "le 5000" in next(x for x in describe_all().splitlines() if ".subsets" in x)


def _quick_member(a, b):
    d = scene(QUICK)
    d["structure"]["nodes"][0]["x"], d["structure"]["nodes"][1]["x"] = a, b
    return d


@pytest.mark.parametrize("a, b, where", [
    ([1.0, 0.0], [1.0, 0.2], "[1.0075, 0.0025]"),       # on the right wall
    ([0.3, 0.0], [0.5, 0.0], "[0.3025, -0.0075]"),     # lying on the floor
])
def test_member_section_through_a_tank_wall(a, b, where):
    d = _quick_member(a, b)
    if a[1] == b[1]:
        d["structure"]["supports"].append({"node": 2, "fix": ["all"]})
    bad(d, "structure.members[0].nodes: member 1 carries solid particles outside the fluid "
           "tank", where)
    d["structure"]["members"][0]["particles"] = False
    parse_scene(d)


@pytest.mark.parametrize("dof", ["uz", "rx", "ry"])
def test_node_monitor_out_of_plane_in_2d(dof):
    d = scene()
    d["output"]["monitors"][0]["dof"] = dof
    bad(d, "output.monitors[0].dof: monitor 'tip_ux'", f"'{dof}' is out of plane in a 2D scene")
    d["output"]["monitors"][0]["dof"] = "rz"
    parse_scene(d)


def test_a_coupled_scene_without_member_particles_is_warned_about():
    d = scene(QUICK)
    assert parse_scene(d).warnings() == []
    for m in d["structure"]["members"]:
        m["particles"] = False
    assert "uncoupled" in parse_scene(d).warnings()[0]


def test_a_2d_coupled_section_not_1_m_deep_is_warned_about():
    d = scene(QUICK)
    d["structure"]["sections"][0].update(shape="square", width=0.02)
    d["structure"]["sections"][0].pop("depth", None)
    (text,) = parse_scene(d).warnings()
    assert text.startswith("structure.sections[0]: section 'plate' is 0.02 m deep"), text


def test_unlikely_choices_are_warned_about():
    d = scene(HYDRO)
    assert parse_scene(d).warnings() == []
    d["scene"]["dt"] = 1e-12
    d["fluid"]["dt_mode"] = "adaptive"
    d["fluid"]["threads"] = 10**4
    dx = d["fluid"]["dx"]
    b = d["fluid"]["blocks"][0]
    d["fluid"]["blocks"].append({"lower": [b["lower"][0], b["upper"][1] + 2 * dx],
                                 "upper": [b["upper"][0], b["upper"][1] + 3 * dx]})
    w = parse_scene(d).warnings()
    assert len(w) == 3, w
    assert w[0].startswith("scene: ") and "steps of dt = 1e-12 s" in w[0]
    assert w[1].startswith("fluid.threads = 10000 exceeds the ")
    assert w[2].startswith("fluid.blocks[1]: one or two particles across axis 1")


def test_force_monitors_name_what_they_need():
    d = scene()
    d["output"]["monitors"] = [{"name": "r", "kind": "support_reaction", "node": 2, "dof": "ux"}]
    bad(d, "output.monitors[0].node: monitor 'r' records the reaction at node 2",
        "supported nodes: [1]")
    d["output"]["monitors"] = [{"name": "v", "kind": "base_shear", "dof": "rz"}]
    bad(d, "output.monitors[0].dof: monitor 'v' of kind 'base_shear' needs dof",
        "['ux', 'uy', 'uz']")
    d["output"]["monitors"] = [{"name": "v", "kind": "base_shear", "dof": "uz"}]
    bad(d, "output.monitors[0].dof:", "out of plane")
    d["output"]["monitors"] = [{"name": "f", "kind": "fluid_force", "dof": "ux"}]
    bad(d, "output.monitors[0].kind: monitor 'f' records the fluid force", "not coupled")
    d["output"]["monitors"] = [{"name": "r", "kind": "support_reaction", "node": 1, "dof": "rz"},
                               {"name": "v", "kind": "base_shear", "dof": "ux"}]
    parse_scene(d)
    q = scene(QUICK)
    q["output"]["monitors"] = [{"name": "f", "kind": "fluid_force", "dof": "ux", "member": 99}]
    bad(q, "output.monitors[0].member: monitor 'f' names member 99")
    q["output"]["monitors"][0]["member"] = q["structure"]["members"][0]["id"]
    parse_scene(q)
