"""Checkpoints and restarts (issue 29): a run killed with SIGKILL after a checkpoint and
restarted with ``launch.py --restart`` equals the uninterrupted run bit for bit (same machine,
same threads), in 2D (the quickstart, coarsened) and 3D (paper case 2 in water, coarsened);
checkpoints are atomic and the last K kept; a restart refuses what is not a run, other code
and another scene, and allows a later end_time.

The coupled runs start with a short warm-up run of the same scene: a run whose numba kernels
are compiled in the process (a cold cache) differs from the runs that load them from the
cache in the last digits (measured: kinetic energy from step 9 of the 2D scene), so the runs
compared must all be warm.
"""
from __future__ import annotations

import json
import os
import random
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from coupling import checkpoint as ckpt
from coupling.config import load_scene
from coupling.faults import ENV as FAULT
from coupling.schema import ConfigError
from structure_solver.asi_gauss.solver import AsiGaussSolver
from structure_solver.interface import BeamSolver

ROOT = Path(__file__).resolve().parents[2]
QUICKSTART = ROOT / "configs/quickstart.toml"
WATER_3D = ROOT / "configs/free_vibration_water_3d.toml"
#: 2D: 60 steps of 0.5 ms, checkpoints every 10 steps, frames every 20
SET_2D = ["--end-time", "0.03", "--set", "fluid.dx=0.01", "--set", "output.interval=0.01",
          "--set", "output.checkpoint_interval=0.005"]
#: 3D: 30 steps, checkpoints every 5 steps, frames every 10 (about 1000 fluid particles)
SET_3D = ["--end-time", "0.015", "--set", "fluid.dx=0.05", "--set", "output.interval=0.005",
          "--set", "output.checkpoint_interval=0.0025"]


def launch(*args, env=None, timeout=600):
    environ = {k: v for k, v in os.environ.items() if k != FAULT}
    environ.update(env or {})
    return subprocess.run([sys.executable, str(ROOT / "launch.py"), *map(str, args), "--quiet"],
                          capture_output=True, text=True, timeout=timeout, env=environ)


def frames(path):
    """{(source, frame): {dataset: array}} of a results.h5."""
    out = {}
    with h5py.File(path / "results.h5") as f:
        for src in ("fluid", "structure"):
            for name, g in f[src]["frames"].items():
                out[src, name] = {k: g[k][()] for k in g} | {"@step": g.attrs["step"],
                                                              "@time": g.attrs["time"]}
        mon = {k: f["monitors"][k][()] for k in f["monitors"]}
        trace_steps = f["trace"]["step"][()]
        restarts = json.loads(f.attrs.get("restarts", "[]"))
    return out, mon, trace_steps, restarts


def assert_same_run(ref, got):
    fr, mr, _, _ = frames(ref)
    fg, mg, trace, restarts = frames(got)
    assert sorted(fr) == sorted(fg)
    for key in fr:
        assert sorted(fr[key]) == sorted(fg[key]), key
        for k in fr[key]:
            a, b = np.asarray(fr[key][k]), np.asarray(fg[key][k])
            assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), (key, k)
    assert sorted(mr) == sorted(mg)
    for k in mr:
        assert np.array_equal(mr[k], mg[k], equal_nan=True), k
    assert (ref / "monitors.csv").read_text() == (got / "monitors.csv").read_text()
    return mg, trace, restarts


def kill_and_restart(tmp_path, scene, sets, n_steps, every):
    """Warm-up, the uninterrupted run, then a run killed at a random step after its first
    checkpoint and restarted; returns (reference folder, restarted folder, kill step)."""
    r = launch(scene, "--out", tmp_path / "warm", *sets[:-2], "--end-time", "0.0015")
    assert r.returncode == 0, r.stdout + r.stderr
    ref, run = tmp_path / "ref", tmp_path / "run"
    r = launch(scene, "--out", ref, *sets)
    assert r.returncode == 0, r.stdout + r.stderr
    seed = random.randrange(10**6)
    kill = random.Random(seed).randrange(every + 1, n_steps)
    print(f"seed {seed}: SIGKILL at step {kill}")
    r = launch(scene, "--out", run, *sets, env={FAULT: f"coordinator:step:{kill}:kill"})
    assert r.returncode != 0 and "killed by signal 9" in r.stdout + r.stderr, r.stdout
    names = ckpt.complete_checkpoints(run)
    assert names and int(names[-1]) == (kill - 1) // every * every
    assert len(names) <= 2                                  # checkpoint_keep = 2
    r = launch("--restart", run)
    assert r.returncode == 0, r.stdout + r.stderr
    return ref, run, kill, int(names[-1])


@pytest.mark.parametrize("scene,sets,n_steps,every", [
    (QUICKSTART, SET_2D, 60, 10), (WATER_3D, SET_3D, 30, 5)], ids=["2d_quickstart", "3d_water"])
def test_killed_run_restarted_equals_the_uninterrupted_run(tmp_path, scene, sets, n_steps,
                                                           every):
    ref, run, kill, from_step = kill_and_restart(tmp_path, scene, sets, n_steps, every)
    mon, trace, restarts = assert_same_run(ref, run)
    # nothing written twice: one monitor row per step, trace steps in order
    assert np.array_equal(mon["step"], np.arange(1, n_steps + 1))
    assert np.all(np.diff(trace) >= 0)
    assert [r["step"] for r in restarts] == [from_step]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["steps"] == n_steps
    assert [r["step"] for r in summary["restarts"]] == [from_step]
    assert "restart of" in (run / "run.log").read_text()


# -- checkpoint files -------------------------------------------------------------------------
def test_state_npz_round_trip_is_exact(tmp_path):
    state = {"solver": {"x": np.random.default_rng(1).random((5, 2)), "kind": np.arange(3,
             dtype=np.int8), "p_prev": None, "dt": 0.1 + 0.2, "n": 7, "ok": True,
             "blob": b"\x00\x01pickle", "empty": {}}, "name": "fluid"}
    ckpt.save_state(str(tmp_path / "s.npz"), state)
    back = ckpt.load_state(str(tmp_path / "s.npz"))
    s, b = state["solver"], back["solver"]
    assert np.array_equal(b["x"], s["x"]) and b["kind"].dtype == np.int8
    assert b["p_prev"] is None and b["dt"] == 0.1 + 0.2 and b["n"] == 7 and b["ok"] is True
    assert b["blob"] == s["blob"] and b["empty"] == {} and back["name"] == "fluid"


def test_checkpoints_are_atomic_and_the_last_k_kept(tmp_path, monkeypatch):
    for step in (10, 20, 30):
        ckpt.write_checkpoint(str(tmp_path), step, {"time": step * 1e-3}, {"fluid": {"a": step}},
                              keep=2)
    assert ckpt.complete_checkpoints(tmp_path) == ["00000020", "00000030"]

    def torn(path, state):     # the disk fills up half-way through the checkpoint of step 40
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(ckpt, "save_state", torn)
    with pytest.raises(OSError):
        ckpt.write_checkpoint(str(tmp_path), 40, {"time": 0.04}, {"fluid": {"a": 40}}, keep=2)
    monkeypatch.undo()
    assert ckpt.complete_checkpoints(tmp_path) == ["00000020", "00000030"]
    (tmp_path / "results.h5").touch()
    (tmp_path / "config.resolved.toml").touch()
    last = ckpt.latest(str(tmp_path))
    assert last.step == 30 and last.state("fluid") == {"a": 30}


# -- bad input --------------------------------------------------------------------------------
def test_restart_of_a_folder_that_is_not_a_run_is_refused(tmp_path):
    r = launch("--restart", tmp_path)
    assert r.returncode == 2 and "not a run folder" in r.stderr
    r = launch("--restart", tmp_path / "missing")
    assert r.returncode == 2 and "no such folder" in r.stderr
    (tmp_path / "results.h5").touch()
    (tmp_path / "config.resolved.toml").touch()
    r = launch("--restart", tmp_path)
    assert r.returncode == 2 and "has no checkpoint" in r.stderr


def _fake_checkpoint(tmp_path, scene):
    """A checkpoint record of ``scene`` written by this code, at step 20."""
    from coupling.config import resolved_dict

    return ckpt.Checkpoint(path=str(tmp_path), step=20, record={
        "time": 20 * scene.scene.dt, "scene": resolved_dict(scene), "code": ckpt.code_version()})


def test_restart_refuses_another_scene_and_names_the_keys(tmp_path):
    sets = ["fluid.dx=0.01", "output.checkpoint_interval=0.005"]
    ck = _fake_checkpoint(tmp_path, load_scene(QUICKSTART, overrides=sets, end_time=0.03))
    other = load_scene(QUICKSTART, overrides=sets + ["fluid.nu=2e-6", "structure.hht_alpha=-0.2"],
                       end_time=0.03)
    with pytest.raises(ckpt.RestartError) as e:
        ckpt.check_restart(ck, other)
    assert "fluid.nu: 1e-06 in the checkpoint, 2e-06 now" in str(e.value)
    assert "structure.hht_alpha" in str(e.value)


def test_restart_allows_a_later_end_time_and_other_intervals_and_says_so(tmp_path):
    sets = ["fluid.dx=0.01", "output.checkpoint_interval=0.005"]
    ck = _fake_checkpoint(tmp_path, load_scene(QUICKSTART, overrides=sets, end_time=0.03))
    later = load_scene(QUICKSTART, overrides=sets + ["output.interval=0.005"], end_time=0.05)
    changed = ckpt.check_restart(ck, later)
    assert changed == ["output.interval: 0.02 in the checkpoint, 0.005 now",
                       "scene.end_time: 0.03 in the checkpoint, 0.05 now"]
    with pytest.raises(ckpt.RestartError, match="not after the checkpoint at step 20"):
        ckpt.check_restart(ck, load_scene(QUICKSTART, overrides=sets, end_time=0.01))


def test_restart_refuses_a_checkpoint_of_other_code(tmp_path):
    scene = load_scene(QUICKSTART, overrides=["output.checkpoint_interval=0.005"])
    ck = _fake_checkpoint(tmp_path, scene)
    ck.record["code"] = dict(ck.record["code"], code_hash="0" * 64)
    with pytest.raises(ckpt.RestartError, match="written by other code"):
        ckpt.check_restart(ck, scene)


def test_code_version_changes_with_the_sources(tmp_path, monkeypatch):
    for pkg in ckpt.PACKAGES:
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "a.py").write_text("x = 1\n")
    monkeypatch.setattr(ckpt, "_SOURCE", str(tmp_path))
    before = ckpt.code_version()["code_hash"]
    (tmp_path / "fluid_solver" / "a.py").write_text("x = 2\n")
    assert ckpt.code_version()["code_hash"] != before


class NoStateSolver(AsiGaussSolver):
    """asi_gauss without the state methods: a solver that cannot be checkpointed."""
    state = BeamSolver.state
    load_state = BeamSolver.load_state


def test_checkpoints_refused_at_load_for_a_solver_without_state(monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    solver = "structure.solver=test_restart:NoStateSolver"
    with pytest.raises(ConfigError, match=r"output\.checkpoint_interval: solver "
                                          r"'test_restart:NoStateSolver' does not implement "
                                          r"state\(\)/load_state\(\)"):
        load_scene(QUICKSTART, overrides=[solver, "output.checkpoint_interval=0.01"])
    load_scene(QUICKSTART, overrides=[solver])     # without checkpoints it runs


def test_wall_clock_checkpoints_and_none_at_the_last_step():
    from coupling.coordinator import Coordinator

    scene = load_scene(QUICKSTART, overrides=["output.checkpoint_wall_minutes=1e-9"],
                       end_time=0.01)
    c = Coordinator(scene=scene, run_id="x", transport=None, output=None)
    assert c._checkpoint_due(3) and not c._checkpoint_due(scene.n_steps)
    scene = load_scene(QUICKSTART, overrides=["output.checkpoint_wall_minutes=60"],
                       end_time=0.01)
    c = Coordinator(scene=scene, run_id="x", transport=None, output=None)
    assert not c._checkpoint_due(3)
