"""Fracture and plastic hinges in coupled scenes (issue 25 part 3), run through launch.py.

* tests/coupling/scenes/fracture_column_2d.toml (100 steps, about a minute here): the column's
  base element fractures under the water's load in the step where its extreme-fibre strain
  first reaches the declared fracture_strain; each side of its particles then moves rigidly
  with its own part (the support side stays, the other follows the free upper part, which has
  no support left and keeps running on its mass); no NaN, no fluid inside a member, status ok,
  the event in the log, summary.json and /structure/events.
* tests/coupling/scenes/plastic_column_2d.toml (100 steps): a hinge forms at the column base
  and the base moment stays at the fully plastic moment Mp (2 %) while the hinge turns.
"""
import csv
import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from coupling.config import load_scene
from structure_solver.member_particles import generate_member_particles
from structure_solver.model import build_frame_model

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "tests/coupling/scenes"


def _launch(scene, out):
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(scene), "--out", str(out),
                        "--quiet"], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    summary = json.loads((out / "summary.json").read_text())
    with open(out / "monitors.csv") as fh:
        rows = list(csv.reader(fh))
    names = [h.split(" [")[0] for h in rows[0]]
    cols = {n: np.array([float(row[k]) for row in rows[1:]]) for k, n in enumerate(names)}
    return summary, cols, r.stdout + r.stderr


def _frames(h5, source, names):
    """{name: (n_frames, ...) array} and times of every frame of ``source``."""
    g = h5[f"{source}/frames"]
    keys = sorted(g)
    return ({n: np.array([g[k][n][()] for k in keys]) for n in names},
            np.array([g[k].attrs["time"] for k in keys]))


@pytest.fixture(scope="module")
def fracture(tmp_path_factory):
    out = tmp_path_factory.mktemp("fracture")
    return (load_scene(SCENES / "fracture_column_2d.toml"),) + _launch(
        SCENES / "fracture_column_2d.toml", out) + (out,)


@pytest.fixture(scope="module")
def plastic(tmp_path_factory):
    out = tmp_path_factory.mktemp("plastic")
    return (load_scene(SCENES / "plastic_column_2d.toml"),) + _launch(
        SCENES / "plastic_column_2d.toml", out) + (out,)


def test_the_column_fractures_when_its_strain_reaches_the_fracture_strain(fracture):
    scene, summary, cols, log, out = fracture
    assert summary["status"] == "ok" and summary["steps"] == scene.n_steps
    fs = scene.structure.materials[0].fracture_strain
    with h5py.File(out / "results.h5") as h5:
        st, t = _frames(h5, "structure", ["element_fractured", "element_fibre_strain", "nodes"])
        ev = {k: h5["structure/events"][k][()] for k in ("kind", "element", "member", "time")}
    broke = st["element_fractured"][:, 0] > 0
    assert broke.any() and not st["element_fractured"][:, 1:].any()
    k = int(np.argmax(broke))             # first frame (= step: one per step) with it broken
    strain = st["element_fibre_strain"][:, 0]
    print(f"fracture at t = {t[k]:.4g} s: fibre strain {strain[k - 1]:.4g} -> {strain[k]:.4g}, "
          f"fracture_strain {fs:g}")
    # the strain crosses the declared value in the step of the event, not before or later
    assert np.all(strain[:k] < fs) and strain[k] >= fs
    assert strain[k] - fs < strain[k] - strain[k - 1]
    assert summary["events"] == [{"kind": "fracture", "time": pytest.approx(t[k]), "step": k,
                                  "element": 0, "member": 1, "end": ""}]
    assert ev["kind"].tolist() == [b"fracture"] and ev["element"].tolist() == [0]
    assert ev["time"][0] == pytest.approx(t[k])
    assert f"event: t = {t[k]:.6g} s (step {k}): element 0 of member 1 fractures" in log
    # the strain warning does not fire on the broken chord
    assert "axial strain" not in log
    # no NaN, no fluid inside a member, the run to its end
    assert np.isfinite(st["nodes"]).all()
    assert cols["time"][-1] == pytest.approx(scene.scene.end_time)
    assert cols["inside"].max() == 0.0 and cols["penetration"].max() == 0.0


def test_each_side_of_the_fracture_moves_with_its_own_part(fracture):
    # the upper part has no support after the fracture: it is pushed off by the water (node
    # row 2, the top of the broken element, moves > 1 dx); the support side of the broken
    # element stays where it was at the fracture (1e-12 m), the other side keeps every
    # distance to its part's first element (rigid-ish: the part bends, 2 % of dx)
    scene, summary, cols, log, out = fracture
    model = build_frame_model(scene.structure, 2)
    p = generate_member_particles(model, scene.fluid.dx)
    dx = scene.fluid.dx
    with h5py.File(out / "results.h5") as h5:
        fl, _ = _frames(h5, "fluid", ["x", "kind"])
        st, t = _frames(h5, "structure", ["element_fractured", "nodes"])
    solid = fl["kind"][0] != 0
    assert np.array_equal(fl["kind"][-1] != 0, solid)
    xs = fl["x"][:, solid]                     # (frames, n_solid, 2), structure's order
    assert np.abs(xs[0] - p.x0[:, :2]).max() < 1e-12
    k = int(np.argmax(st["element_fractured"][:, 0] > 0))
    side_a = (p.element == 0) & (p.xi < 0)
    side_b = (p.element == 0) & (p.xi >= 0)
    upper = p.element == 1
    assert np.abs(xs[k:, side_a] - xs[k, side_a]).max() < 1e-12
    top = model.elements[0, 1]
    assert np.linalg.norm(st["nodes"][-1, top] - st["nodes"][k, top]) > 0.5 * dx
    moved = np.linalg.norm(xs[-1, side_b] - xs[k, side_b], axis=1)
    assert moved.min() > 0.5 * dx              # the parts separated
    for frame in (k + 10, -1):
        d0 = np.linalg.norm(xs[k, side_b][:, None] - xs[k, upper][None], axis=-1)
        d1 = np.linalg.norm(xs[frame, side_b][:, None] - xs[frame, upper][None], axis=-1)
        print(f"frame {frame}: side B to element 1 distances change by up to "
              f"{np.abs(d1 - d0).max() / dx:.3g} dx")
        assert np.abs(d1 - d0).max() < 0.02 * dx
        d0 = np.linalg.norm(xs[k, side_b][:, None] - xs[k, side_b][None], axis=-1)
        d1 = np.linalg.norm(xs[frame, side_b][:, None] - xs[frame, side_b][None], axis=-1)
        assert np.abs(d1 - d0).max() < 1e-9 * dx


def test_the_base_moment_stays_at_mp_while_the_hinge_turns(plastic):
    scene, summary, cols, log, out = plastic
    assert summary["status"] == "ok" and summary["steps"] == scene.n_steps
    mat, sec = scene.structure.materials[0], scene.structure.sections[0]
    mp = mat.yield_stress * sec.depth * sec.width ** 2 / 4      # rectangle, bending in-plane
    with h5py.File(out / "results.h5") as h5:
        st, t = _frames(h5, "structure", ["element_hinge", "element_section_forces",
                                          "displacement", "nodes"])
    model = build_frame_model(scene.structure, 2)
    hinge = st["element_hinge"][:, 0]
    k = int(np.argmax(hinge != 0))
    assert hinge[k] == -1 and np.all(hinge[k:] == -1)            # at the base end, for good
    assert not st["element_hinge"][:, 1:].any()
    # the hinge turns: the rotation of the node above the base grows every step after it forms
    rz = st["displacement"][:, model.elements[0, 1], 5]
    turning = np.flatnonzero(np.diff(np.abs(rz)) > 0) + 1
    turning = turning[turning > k]
    assert turning.size > 0.9 * (len(t) - 1 - k) and np.abs(rz[-1]) > 2 * np.abs(rz[k])
    ratio = np.abs(st["element_section_forces"][turning, 0, 5]) / mp
    print(f"hinge at t = {t[k]:.4g} s; base moment / Mp while it turns "
          f"{ratio.min():.4f} .. {ratio.max():.4f} over {turning.size} steps; rotation "
          f"{rz[k]:.3g} -> {rz[-1]:.3g} rad")
    assert np.all(np.abs(ratio - 1.0) < 0.02)
    assert summary["events"] == [{"kind": "hinge", "time": pytest.approx(t[k]), "step": k,
                                  "element": 0, "member": 1, "end": "A"}]
    assert f"element 0 of member 1 first plastic hinge at end A" in log
    assert np.isfinite(st["nodes"]).all()
    assert cols["inside"].max() == 0.0


class _Wire:
    """Transport stand-in: hands the adapter fixed loads and keeps what it publishes."""

    class keys:
        motion, loads = "motion", "loads"

    def __init__(self, loads):
        self.loads, self.sent = loads, []

    def publisher(self, key):
        return key

    subscriber = publisher

    def receive(self, sub, **kw):
        from coupling.protocol import Message
        return Message(type="loads", src="fluid", step=kw["step"], t=0.0,
                       body={"element_loads": self.loads})

    def publish(self, pub, msg):
        self.sent.append(msg)


def test_the_motion_message_carries_the_new_lumping_map_once(capsys):
    # the structure process alone, fed a growing tip force on the fracture column: the step of
    # the fracture sends lumping_map (each side of the broken element on its neighbour, xi
    # beyond +-1, or at xi = +-1 on a node without one), later steps do not; its strain is
    # sent as 0 from that step
    from coupling.adapters.structure import StructureAdapter
    scene = load_scene(SCENES / "fracture_column_2d.toml")
    ne = 4
    loads = np.zeros((ne, 2, 6))
    wire = _Wire(loads)
    a = StructureAdapter(scene, wire)
    p = a.particles
    replies = []
    for step in range(1, 40):
        loads[3, 1, 0] = 40.0 * step            # at the top node (end B of the last element)
        replies.append(a.phase("structure_6", step, step * scene.dt, []))
        if any(r.get("events") for r in replies):
            break
    for extra in (step + 1, step + 2):
        replies.append(a.phase("structure_6", extra, extra * scene.dt, []))
    with_map = [m for m in wire.sent if "lumping_map" in m.body]
    assert len(with_map) == 1 and with_map[0].step == step
    lm = with_map[0].body["lumping_map"]
    e = replies[step - 1]["events"][0]["element"]     # a column: element rows 0..3 upward
    a_side = (p.element == e) & (p.xi < 0)
    b_side = (p.element == e) & (p.xi >= 0)
    if e == 0:                                   # the support node has no other element
        assert np.all(lm["element"][a_side] == 0) and np.all(lm["xi"][a_side] == -1.0)
    else:
        assert np.all(lm["element"][a_side] == e - 1) and np.all(lm["xi"][a_side] > 1.0)
    if e == ne - 1:
        assert np.all(lm["element"][b_side] == e) and np.all(lm["xi"][b_side] == 1.0)
    else:
        assert np.all(lm["element"][b_side] == e + 1) and np.all(lm["xi"][b_side] < -1.0)
    rest = ~(a_side | b_side)
    assert np.array_equal(lm["element"][rest], p.element[rest])
    assert np.array_equal(lm["xi"][rest], p.xi[rest])
    assert all(m.body["element_strain"][e] == 0.0 for m in wire.sent[step - 1:])
    assert wire.sent[step - 2].body["element_strain"][e] != 0.0
    assert replies[step - 1]["events"][0]["kind"] == "fracture"
    assert not any("events" in r for r in replies[step:])
    assert capsys.readouterr().out.count("fractures") == 1
