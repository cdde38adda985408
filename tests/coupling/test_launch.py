"""launch.py as a user runs it: a real solver process, killed mid-run, stops everything."""
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import h5py

ROOT = Path(__file__).resolve().parents[2]
SCENE = ROOT / "tests/coupling/scenes/cantilever_2d.toml"


def test_structure_only_scene_runs(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(SCENE), "--out", str(tmp_path),
                        "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "ok" and s["steps"] == 50
    assert (tmp_path / "config.resolved.toml").exists()
    with h5py.File(tmp_path / "results.h5", "r") as f:
        assert len(f["structure/frames"]) == 6
        assert f["monitors/tip_uy"].shape == (50,)


def start_long_run(tmp_path):
    """launch.py on the cantilever for a very long time; returns (proc, lines, structure pid)."""
    proc = subprocess.Popen([sys.executable, str(ROOT / "launch.py"), str(SCENE), "--out",
                             str(tmp_path), "--end-time", "1000"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines, pid = [], None

    def read():
        for line in proc.stdout:
            lines.append(line)
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    t_end = time.monotonic() + 240
    while pid is None and time.monotonic() < t_end:
        for line in list(lines):
            m = re.search(r"\[structure\] ready \(pid (\d+)\)", line)
            if m:
                pid = int(m.group(1))
        time.sleep(0.05)
    assert pid is not None, "".join(lines)
    return proc, lines, reader, pid


def _kill_run(proc, structure_pid):
    """Kill launch.py and the structure process if launch.py is still running (the test
    failed); a no-op otherwise, so the checks after it still see what launch.py left."""
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    try:
        os.kill(structure_pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def wait_stepping(lines, proc, timeout=240):
    """Until the progress bar shows step 2 or later: the processes have finished their
    one-time setup (numba loading or, with a cold cache, compiling, which no signal
    interrupts) and are time stepping."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end and proc.poll() is None:
        if any(re.search(r"step ([2-9]|\d\d+)/", line) for line in list(lines)):
            return
        time.sleep(0.05)
    raise AssertionError("the run did not start stepping:\n" + "".join(lines))


def assert_gone(pid):
    """The structure process (pid) did not outlive launch.py."""
    time.sleep(0.5)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return
    raise AssertionError("the structure process outlived launch.py")


def test_ctrl_c_stops_everything_cleanly(tmp_path):
    proc, lines, reader, pid = start_long_run(tmp_path)
    try:
        wait_stepping(lines, proc)
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=15)
    finally:  # a failed test must not leave a 1000 s run loading the machine
        _kill_run(proc, pid)
    reader.join(timeout=5)
    assert code == 130, "".join(lines)
    assert_gone(pid)
    with h5py.File(tmp_path / "results.h5", "r") as f:
        assert f["monitors/tip_uy"].shape[0] > 0


def test_sigterm_stops_everything_like_ctrl_c(tmp_path):
    """SIGTERM killed launch.py alone (rc 143, nothing said); the coordinator then failed
    writing to the closed pipe, and summary.json said BrokenPipeError."""
    proc, lines, reader, pid = start_long_run(tmp_path)
    try:
        wait_stepping(lines, proc)
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=15)
    finally:
        _kill_run(proc, pid)
    reader.join(timeout=5)
    log = "".join(lines)
    assert code == 143, log
    assert "interrupted by SIGTERM: stopping all processes" in log, log
    assert "run failed: stopped by SIGTERM" in log, log
    assert_gone(pid)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["reason"] == "stopped by a signal (SIGTERM)", s


def test_killed_solver_stops_launch_within_10_s(tmp_path):
    proc, lines, reader, pid = start_long_run(tmp_path)
    try:
        time.sleep(2.0)  # let it run a few hundred steps
        os.kill(pid, signal.SIGKILL)
        t_kill = time.monotonic()
        code = proc.wait(timeout=30)
        elapsed = time.monotonic() - t_kill
    finally:
        _kill_run(proc, pid)
    reader.join(timeout=5)
    log = "".join(lines)
    assert code != 0
    assert elapsed < 10.0, f"launch.py took {elapsed:.1f} s to stop"
    assert "process 'structure' was killed by signal 9" in log, log
    with h5py.File(tmp_path / "results.h5", "r") as f:
        assert len(f["structure/frames"]) >= 1
        assert f["monitors/tip_uy"].shape[0] > 10
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "error" and "structure" in s["reason"]


def test_structure_divergence_stops_the_run_with_its_message(tmp_path):
    import tomllib
    from coupling.config import dumps_toml
    with open(SCENE, "rb") as f:
        d = tomllib.load(f)
    d["structure"].update(newton_max_iterations=1, newton_tolerance=1e-14)
    d["structure"]["loads"][0]["value"] = 5e7
    scene = tmp_path / "diverging.toml"
    scene.write_text(dumps_toml(d))
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(scene), "--out",
                        str(tmp_path / "out"), "--quiet"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode != 0
    log = r.stdout + r.stderr
    assert "StructureDivergence" in log and "Newton did not converge" in log
    assert "process 'structure' exited with code 1" in log
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["status"] == "error" and "Newton did not converge" in s["reason"]
