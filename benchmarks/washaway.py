"""Washaway scenes (issue 25): a bore and its debris break a frame loose; one table.

    python benchmarks/washaway.py [--case 2d 2d_fine 3d] [--out runs/washaway]

Runs each scene through launch.py (2d: configs/washaway_2d.toml, 10 mm; 2d_fine:
benchmarks/scenes/washaway_2d_fine.toml, the same at 5 mm; 3d: configs/washaway_3d.toml) and
prints, per scene: the first plastic hinge and every fracture (time, element, member), the
peak base shear, the debris speed just before it first touches the upstream column, the
impulse of that impact (the column's contact force summed over the steps of the contact)
against the debris' momentum change over the same steps (they differ by the water's push on
the debris meanwhile), where the debris and the frame end up, the checks of the issue (status
ok, no particle outside the tank, the most fluid particles inside a member, no NaN) and the
cost per step (fluid, structure, of which contact, exchange).  Default: the 2d case only;
2d_fine takes ~30-40 minutes, 3d ~5-10 minutes on 2 cores.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tomllib

import h5py
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CASES = {"2d": os.path.join(ROOT, "configs", "washaway_2d.toml"),
         "2d_fine": os.path.join(ROOT, "benchmarks", "scenes", "washaway_2d_fine.toml"),
         "3d": os.path.join(ROOT, "configs", "washaway_3d.toml")}


def debris_mass(scene: dict) -> float:
    """Mass of the body 'debris' (per metre of depth in 2D): rho A L of its members."""
    st = scene["structure"]
    body = next(b for b in st["bodies"] if b["name"] == "debris")
    nodes = {n["id"]: np.array(n["x"]) for n in st["nodes"]}
    mats = {m["name"]: m for m in st["materials"]}
    secs = {s["name"]: s for s in st["sections"]}
    mass = 0.0
    for mem in st["members"]:
        if mem["id"] in body["members"]:
            a, b = mem["nodes"]
            sec = secs[mem["section"]]
            area = sec["width"] * sec.get("depth", sec["width"])
            mass += mats[mem["material"]]["rho"] * area * np.linalg.norm(nodes[b] - nodes[a])
    return mass


def analyse(run_dir: str, scene: dict) -> dict:
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    with h5py.File(os.path.join(run_dir, "results.h5")) as f:
        m = {k: f["monitors"][k][()] for k in f["monitors"]}
        frames = f["structure/frames"]
        last = frames[sorted(frames)[-1]]
        nodes = last["nodes"][()]
    fixed = {s["node"] for s in scene["structure"]["supports"]}
    ids = [n["id"] for n in scene["structure"]["nodes"]]
    body = next(b for b in scene["structure"]["bodies"] if b["name"] == "debris")
    debris_nodes = {n for mem in scene["structure"]["members"] if mem["id"] in body["members"]
                    for n in mem["nodes"]}
    frame_rows = [k for k, i in enumerate(ids) if i not in fixed and i not in debris_nodes]
    t, dt = m["time"], scene["scene"]["dt"]
    out = {"status": summary["status"], "steps": summary["steps"],
           "wall": summary["wall_seconds"], "events": summary.get("events", []),
           "peak_base_shear": float(np.abs(m["base_shear"]).max()),
           "outside": float(m["outside"].max()), "inside": float(m["inside"].max()),
           "nan": int(sum(np.count_nonzero(~np.isfinite(v)) for v in m.values())),
           "debris_x": float(m["debris_x"][-1]),
           "frame_x": float(nodes[frame_rows, 0].mean()),
           "coupling": summary["coupling"]}
    col = m["column_contact_fx"]
    # the column's lowest particles rest on the floor (forces of rounding size): an impact is
    # a force above a thousandth of the peak
    hit = np.flatnonzero(np.abs(col) > 1e-3 * np.abs(col).max()) if np.any(col) else col[:0]
    if hit.size:
        first = hit[0]
        gaps = np.flatnonzero(np.diff(hit) > 1)
        end = hit[gaps[0]] if gaps.size else hit[-1]     # the first contact episode
        before, after = max(first - 1, 0), min(end + 1, t.size - 1)
        out.update(impact_time=float(t[first]), impact_speed=float(m["debris_vx"][before]),
                   impulse=float(-col[first:end + 1].sum() * dt),
                   momentum_change=float(debris_mass(scene) * (m["debris_vx"][after]
                                                               - m["debris_vx"][before])))
    return out


def report(name: str, r: dict, dim: int) -> None:
    unit = "N/m" if dim == 2 else "N"
    print(f"\n== {name}: status {r['status']}, {r['steps']} steps, {r['wall']:.0f} s wall")
    hinges = [e for e in r["events"] if e["kind"] == "hinge"]
    if hinges:
        h = hinges[0]
        print(f"first hinge      t = {h['time']:.4g} s  element {h['element']} of member "
              f"{h['member']} (end {h['end']})")
    for e in (e for e in r["events"] if e["kind"] == "fracture"):
        print(f"fracture         t = {e['time']:.4g} s  element {e['element']} of member "
              f"{e['member']}")
    print(f"peak base shear  {r['peak_base_shear']:.4g} {unit}")
    if "impact_time" in r:
        p = "N s/m" if dim == 2 else "N s"
        print(f"debris impact    t = {r['impact_time']:.4g} s at {r['impact_speed']:.3g} m/s; "
              f"impulse {r['impulse']:.4g} {p}, debris momentum change "
              f"{r['momentum_change']:.4g} {p}")
    else:
        print("debris impact    the debris never touched the upstream column")
    print(f"end positions    debris centre x = {r['debris_x']:.3f} m, frame nodes' mean x = "
          f"{r['frame_x']:.3f} m")
    print(f"checks           outside {r['outside']:.0f}, most inside a member {r['inside']:.0f}, "
          f"NaN {r['nan']}")
    c = r["coupling"]
    n = max(c["steps_measured"], 1)
    print(f"cost per step    fluid {1e3 * c['fluid_step_seconds'] / n:.1f} ms, structure "
          f"{1e3 * c['structure_step_seconds'] / n:.1f} ms (contact "
          f"{1e3 * c.get('contact_seconds', 0.0) / n:.1f} ms), exchange "
          f"{1e3 * c['exchange_seconds'] / n:.1f} ms, step {1e3 * c['step_seconds'] / n:.1f} ms")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", nargs="+", choices=sorted(CASES), default=["2d"])
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "washaway"))
    ap.add_argument("--analyse-only", action="store_true",
                    help="re-read the runs in --out instead of running them")
    args = ap.parse_args(argv)
    failed = 0
    for name in args.case:
        with open(CASES[name], "rb") as f:
            scene = tomllib.load(f)
        run_dir = os.path.join(args.out, name)
        if not args.analyse_only:
            r = subprocess.run([sys.executable, os.path.join(ROOT, "launch.py"), CASES[name],
                                "--out", run_dir, "--quiet"])
            failed += r.returncode != 0
        report(name, analyse(run_dir, scene), scene["scene"]["dimension"])
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
