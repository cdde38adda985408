"""Across hosts, on one host (issue 29): the README's multi-host recipe through a router.

A Zenoh router (``python -m coupling.router``) listens on a free loopback port; the three
processes are started one by one exactly as the README's "Running the processes on different
hosts" section says, in client mode through that router, and the result must equal the
peer-mode run of ``launch.py`` bit for bit (the transport carries the data, it must not
change it): every frame and monitor dataset, NaNs compared as equal.
"""
import os
import re
import signal
import subprocess
import sys
import tomllib
from pathlib import Path

import h5py
import numpy as np

from coupling.config import dumps_toml
from coupling.supervisor import free_ports

ROOT = Path(__file__).resolve().parents[2]
END = "0.01"        # 20 steps of the quickstart, frames at 0, 0.005, 0.01 s


def _datasets(path):
    out = {}
    with h5py.File(path) as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) and not name.startswith("trace")
                     else None)
    return out


def _readme_commands():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Running the processes on different hosts", 1)[1].split("\n## ")[0]
    return re.findall(r"^(python -m \S+ scene\.toml.*?)\s+# host", section, re.M), section


def test_client_mode_through_a_router_equals_the_peer_run(tmp_path):
    commands, section = _readme_commands()
    assert [c.split()[2] for c in commands] == ["coupling.coordinator", "fluid_solver",
                                                "structure_solver"]
    assert "python -m coupling.router" in section
    port, = free_ports(1)
    data = tomllib.loads((ROOT / "configs/quickstart.toml").read_text())
    data["output"]["interval"] = 0.005
    (tmp_path / "peer.toml").write_text(dumps_toml(data))
    data["transport"] = {"mode": "client", "router": f"tcp/127.0.0.1:{port}",
                         "run_id": "router-test"}
    (tmp_path / "scene.toml").write_text(dumps_toml(data))

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    router = subprocess.Popen([sys.executable, "-m", "coupling.router",
                               f"tcp/127.0.0.1:{port}"], cwd=tmp_path, env=env,
                              stdout=subprocess.PIPE, text=True)
    procs = []
    try:
        assert "listening" in router.stdout.readline()
        for cmd in commands:               # the README's lines, run from the scene's folder
            argv = cmd.replace("runs/x", "out").split() + ["--end-time", END]
            argv[0] = sys.executable
            procs.append(subprocess.Popen(argv, cwd=tmp_path, env=env, text=True,
                                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT))
        logs = [p.communicate(timeout=900)[0] for p in procs]
        assert [p.returncode for p in procs] == [0, 0, 0], "\n".join(logs)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        router.send_signal(signal.SIGTERM)
        router.wait(timeout=30)
    assert router.returncode == 0

    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), "peer.toml", "--out", "peer",
                        "--end-time", END, "--quiet"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    client, peer = _datasets(tmp_path / "out/results.h5"), _datasets(tmp_path / "peer/results.h5")
    assert client.keys() == peer.keys()
    assert any(k.startswith("fluid/frames/000002") for k in client)
    different = [k for k in client if not np.array_equal(client[k], peer[k], equal_nan=True)]
    assert not different, different
