"""The coarse 2D washaway (configs/washaway_2d.toml) through launch.py, to just after the
upstream column breaks (0.45 s of its 1.6 s; the whole run and the 3D scene:
benchmarks/washaway.py): the bore carries the debris to the frame, the upstream column base
forms a plastic hinge and fractures (the bore breaks it just before the debris arrives), and the run goes on with status ok, no particle outside the
tank, no fluid particle inside a member and no NaN in any monitor."""
import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def test_bore_and_debris_break_the_upstream_column(tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"),
                        str(ROOT / "configs/washaway_2d.toml"), "--out", str(out),
                        "--end-time", "0.45", "--quiet"], capture_output=True, text=True,
                       timeout=1500)
    assert r.returncode == 0, r.stdout + r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "ok"
    with h5py.File(out / "results.h5") as f:
        m = {k: f["monitors"][k][()] for k in f["monitors"]}
        events = f["structure/events/kind"][()].astype(str).tolist()
    assert all(np.all(np.isfinite(v)) for v in m.values())
    assert m["outside"].max() == 0 and m["inside"].max() == 0
    # the bore carries the debris at > 1 m/s to the frame (x = 1.2 m), which it breaks first
    assert m["debris_vx"].max() > 1.0 and m["debris_x"].max() > 1.1
    first = {e["kind"]: e for e in reversed(summary["events"])}
    assert first["hinge"]["member"] == 1 and first["fracture"]["member"] == 1
    assert 0.3 < first["hinge"]["time"] <= first["fracture"]["time"] < 0.45
    assert events.count("fracture") == sum(e["kind"] == "fracture" for e in summary["events"])
    assert "fractures" in r.stdout + r.stderr                  # the log line of the event
