"""A long coupled run (issue 29 item 5): messages, memory and file size over 10^5 steps.

    python benchmarks/long_run.py [--steps 100000] [--out runs/long_run]

The closed gate of configs/closed_gate_2d.toml at dx = 0.02 m (225 water particles, a gate
of 2 x 20 solid particles), dt 5e-4 s, a frame every 1000 steps and every monitor at every
step, run through launch.py.  While it runs, the resident memory (VmRSS) of the coordinator
and of both solver processes is sampled every 2 s.  Prints one table:

* messages: the data messages published and received by each solver (the transport's
  counters in summary.json; ``receive`` checks every message's step, so a lost one stops
  the run with a timeout and a reordered one with a ProtocolError): loads published by the
  fluid = received by the structure = steps, and likewise the motions;
* memory: each process's RSS at 10 % of the run and at its end, and the drift of a linear
  fit over the last 90 % (MB per 10^4 steps);
* file size: results.h5 against the bytes its datasets hold (frames, monitors, trace).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
import tomllib

import h5py
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
from coupling.config import dumps_toml  # noqa: E402

PROCESSES = ("coupling.coordinator", "fluid_solver", "structure_solver")


def scene(steps: int) -> dict:
    with open(os.path.join(ROOT, "configs", "closed_gate_2d.toml"), "rb") as f:
        d = tomllib.load(f)
    d["scene"]["name"] = "long_run"
    d["scene"]["end_time"] = steps * d["scene"]["dt"]
    d["fluid"]["dx"] = 0.02
    d["output"]["interval"] = 1000 * d["scene"]["dt"]
    d["transport"] = {"step_timeout": 600.0}
    return d


def _children(pid: int) -> dict[str, int]:
    """PIDs of the run's three processes (the launcher's children), by module."""
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                argv = f.read().split(b"\0")
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except OSError:
            continue
        if ppid != pid:
            continue
        for name in PROCESSES:
            if name.encode() in argv:
                out[name] = int(entry)
    return out


def _rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def sample_memory(proc, samples, stop):
    """Every 2 s: (wall s, {process: RSS MB}) of the launcher's children."""
    t0 = time.monotonic()
    while not stop.is_set() and proc.poll() is None:
        rss = {n: _rss_mb(p) for n, p in _children(proc.pid).items()}
        if rss:
            samples.append((time.monotonic() - t0, rss))
        stop.wait(2.0)


def dataset_bytes(path) -> int:
    """Bytes the datasets of an HDF5 file hold (uncompressed)."""
    items = []
    with h5py.File(path) as f:
        f.visititems(lambda n, o: items.append(o.size * o.dtype.itemsize)
                     if isinstance(o, h5py.Dataset) else None)
    return sum(items)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "long_run"))
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "long_run.toml")
    with open(path, "w") as f:
        f.write(dumps_toml(scene(args.steps)))
    run = os.path.join(args.out, "run")
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, os.path.join(ROOT, "launch.py"), path, "--out", run,
                             "--quiet"])
    samples, stop = [], threading.Event()
    th = threading.Thread(target=sample_memory, args=(proc, samples, stop), daemon=True)
    th.start()
    rc = proc.wait()
    stop.set()
    th.join()
    wall = time.monotonic() - t0
    if rc != 0:
        print(f"run failed (exit {rc}); see {run}/run.log")
        return rc
    with open(os.path.join(run, "summary.json")) as f:
        summary = json.load(f)
    rep = summary["reports"]
    steps = summary.get("steps", args.steps)
    fluid = rep["fluid_apply"]["messages"] if "fluid_apply" in rep else \
        rep["fluid_apply_1_5"]["messages"]
    structure = rep["structure_6"]["messages"]
    print(f"long run: {steps} coupled steps in {wall:.0f} s ({1e3 * wall / steps:.2f} ms/step)")
    print(f"{'messages':<28}{'published':>12}{'received':>12}")
    print(f"{'fluid (loads / motions)':<28}{fluid['published']:>12}{fluid['received']:>12}")
    print(f"{'structure (motions / loads)':<28}{structure['published']:>12}"
          f"{structure['received']:>12}")
    lost = (fluid["published"] - structure["received"], structure["published"] - fluid["received"])
    print(f"lost or duplicated: loads {lost[0]}, motions {lost[1]} (status {summary['status']})")
    print(f"{'memory [MB]':<24}{'at 10 %':>10}{'end':>10}{'drift / 1e4 steps':>20}")
    if samples:
        times = np.array([t for t, _ in samples])
        for name in PROCESSES:
            pts = [(t, r[name]) for t, r in samples if r.get(name) is not None]
            if len(pts) < 4:
                continue
            t, r = np.array(pts).T
            keep = t >= 0.1 * times[-1]
            slope = np.polyfit(t[keep], r[keep], 1)[0] if keep.sum() > 2 else float("nan")
            per_1e4 = slope * wall / steps * 1e4
            print(f"{name:<24}{r[keep][0]:>10.1f}{r[-1]:>10.1f}{per_1e4:>20.2f}")
    h5 = os.path.join(run, "results.h5")
    size, held = os.path.getsize(h5), dataset_bytes(h5)
    print(f"results.h5: {size / 1e6:.2f} MB on disk, datasets hold {held / 1e6:.2f} MB "
          f"({size / held:.2f} x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
