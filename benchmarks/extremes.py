"""Stability at the extremes (issue 26 item 3), the cases too long for tests: one command, one
table of case -> outcome and its numbers.

    python benchmarks/extremes.py [--case density,stiffness,hht,impact,long] [--steps 10000]
                                  [--end-time T] [--out runs/extremes]

Every case runs a scene through launch.py and reports ``stable`` (exit 0, every monitor
finite, no fluid inside a member) with its numbers, or ``stopped`` with the first line of the
diagnostic that stopped it (and the step, where the message names one).

* ``density``: rho_s / rho_w = 0.1, 0.3, 1, 10 for (a) the free box of
  tests/coupling/scenes/floating_box_2d.toml, set at its Archimedes draft (ratio <= 1) or at
  mid-depth (10, with contact on), and (b) the clamped post of paper case 1
  (configs/hydrostatic_bending_beam_2d.toml at dx = 0.02 m, its ramped tip load): the box's
  heave about the draft, the post's tip deflection against the static P L^3 / 3 EI, the
  largest fluid speed;
* ``stiffness``: the same post at E = 1e5, 1e6, 7.93e7 (the paper's) and 2.1e11 Pa at the
  paper's dt 5e-4 s, the tip load scaled with E (the static deflection stays 0.15 L), rho_s
  at the paper's 491 (steel's 7850 at 2.1e11);
* ``hht``: the same post (the paper's E and rho_s) at structure.hht_alpha = -1/3 (the paper's)
  and 0 (no numerical damping);
* ``impact``: the quickstart dam break at dx = 0.01 m with fluid.dt_mode = "adaptive" (scene.dt
  2e-3 s, the coupling step and the cap of the fluid's steps), through
  the plate and the far-wall impact to 0.6 s: particles_outside (the wall safety net's count),
  the largest particle pressure (monitor max_pressure, every step) against rho g H (H = 0.3 m),
  the largest speed; the fixed-dt run beside it;
* ``long``: still water around the unloaded case 1 post (dx = 0.02 m, dt 5e-4) for ``--steps``
  steps, with coupling.volume_correction on and off: drift of the floor pressure (probe at
  x = 0.05 m, 2 cm above the floor), of the free surface (twice the fluid's centre of mass, from
  its potential energy over its weight) and of the solid
  particles' total volume (eqs 37-39): the mean over the last 10 % of the run minus the mean
  over the first 10 %.

Measured (2 shared cores, --end-time 0.25; the post's static tip P L^3 / 3 EI = 22.5 mm; at
0.25 s the ramp has just reached full load):

* density, free box: 0.1 stable (centre +1.5 mm from the draft, +-0.7 mm, vmax 0.12 m/s), 0.3
  stable (+0.4 +-1.1 mm), 1 stable (at rest, vmax 0.004 m/s); 10 sinks from mid-depth onto the
  floor (centre -72.6 mm) and traps water: 3 fluid particles inside it at the floor impact,
  vmax 5.4 m/s in the squeezed film, no stop;
* density, post: 0.1, 0.3, 1, 10 stable, tip 1.068-1.071 x static at the end of the ramp
  (shear adds ~9 % at L / h = 3), vmax 0.70 m/s at 0.1 (kicks from 0.11 s on) against 0.24
  at 0.3-10.  Below the range the explicit exchange fails: 0.07 stopped at step 484
  (FluidBlowUp: the structure's motion moves a solid particle by 0.12 m > h), 0.05 ran to
  the end with water at 14.6 m/s and 2 particles inside the post (not caught: 14.6 m/s x dt
  = 7 mm < h), 0.03 and 0.01 stopped at steps 7 and 5 after the tip grew about -5x per step
  (the added-mass signature).  The loader warns below rho_s / rho_w = 0.1
  (coupling.config.LIGHT_MEMBER);
* stiffness: E = 1e5, 1e6, 7.93e7, 2.1e11 Pa all stable at dt 5e-4 s, tip 0.72 / 0.98 /
  1.07 / 1.06 x static at 0.25 s (the soft posts lag their ramp: first wet mode of a few
  Hz), vmax 0.17-0.25 m/s;
* impact (dx 0.01 m, 0.6 s): no particle through a wall, largest particle pressure 6.96
  rho g H at the plate impact (t = 0.206 s), vmax 4.31 m/s, for fixed dt 5e-4 s (192 s wall)
  and adaptive under a 5e-4 s cap (identical: its CFL step 0.9 C h / v = 6e-4 s never went
  under the cap, hence the 2e-3 s cap now; the fluid-only dx 0.025 m run of
  tests/coupling/test_extremes.py peaks at 10.2 rho g H, one particle at the wall);
* long, 2000 steps (1 s) of the unloaded post, volume_correction on / off: floor probe 1724
  Pa against rho g (H - z) = 1766, swinging with a std of 655 / 683 Pa, mean drift -13 / +27
  Pa; free surface +2.24 / +2.29 mm (0.11 dx, the start transient settling: vmax 0.23 m/s);
  solid volume +9e-5 % / 0 (eqs 37-39 keep the undeformed post's volume; without them it is
  V0 by construction); no fluid inside the post.
* long, 10^4 steps (5 s), on / off: no stop and no fluid inside, but the water around the
  post heats up from t ~ 2.2 s: vmax 3.47 / 2.03 m/s (the fluid-only tank at the same dx:
  0.31 m/s), free surface +5.4 / +10.0 mm, floor probe mean drift -6 / -63 Pa (std 879 /
  783 Pa), solid volume drift < 1e-5 % / 0 (1296 / 684 s wall).
"""
from __future__ import annotations

import argparse
import copy
import math
import os
import subprocess
import sys
import time
import tomllib

import h5py
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
from coupling.config import dumps_toml  # noqa: E402

BEAM = os.path.join(ROOT, "configs", "hydrostatic_bending_beam_2d.toml")
BOX = os.path.join(ROOT, "tests", "coupling", "scenes", "floating_box_2d.toml")
QUICK = os.path.join(ROOT, "configs", "quickstart.toml")
RATIOS = (0.1, 0.3, 1.0, 10.0)
RHO_W, G = 1000.0, 9.81
#: still water faster than this [m/s] is reported: the fluid-only tank at the same dx stays
#: below 0.31 m/s over 10^4 steps
STILL_SPEED = 0.5


def load(path):
    with open(path, "rb") as f:
        return tomllib.load(f)


def run(data, out):
    """launch.py on ``data``; (outcome, monitors or {}, wall seconds)."""
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, "scene.toml")
    with open(path, "w") as f:
        f.write(dumps_toml(data))
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, os.path.join(ROOT, "launch.py"), path, "--out",
                        os.path.join(out, "run"), "--quiet"], capture_output=True, text=True)
    wall = time.monotonic() - t0
    mon = {}
    h5 = os.path.join(out, "run", "results.h5")
    if os.path.exists(h5):
        with h5py.File(h5) as f:
            if "monitors" in f:
                mon = {k: f["monitors"][k][()] for k in f["monitors"]}
    if r.returncode != 0:
        return "stopped: " + diagnostic(r.stdout + r.stderr), mon, wall
    bad = [k for k, v in mon.items() if not np.all(np.isfinite(v))]
    if bad:
        return f"NaN carried in {bad}", mon, wall
    if "inside" in mon and mon["inside"].max() > 0:
        return f"fluid inside the member ({int(mon['inside'].max())} particles)", mon, wall
    return "stable", mon, wall


def diagnostic(log):
    """The line of the log that names the cause (an error line), shortened."""
    keys = ("Divergence", "BlowUp", "Error", "error", "failed", "non-finite", "exceeds")
    lines = [ln.strip() for ln in log.splitlines() if ln.strip()]
    for ln in lines:
        if any(k in ln for k in keys) and "Traceback" not in ln:
            return ln[:220]
    return lines[-1][:220] if lines else "(no output)"


def monitor(name, kind, **kw):
    return {"name": name, "kind": kind, **kw}


# ---- density ratio ---------------------------------------------------------------------------

def box_scene(ratio, end_time):
    d = load(BOX)
    d["scene"].update(name=f"box_{ratio:g}", end_time=end_time)
    d["structure"]["materials"][0]["rho"] = ratio * RHO_W
    h = d["structure"]["sections"][0]["width"]
    if ratio <= 1.0:                     # centre at the Archimedes draft below the surface
        yc = 0.2 + h / 2 - ratio * h
    else:                                # sinks: from mid-depth, contact with the walls on
        yc = 0.1
        d["structure"]["contact"] = {"restitution": 0.3, "friction": 0.3}
        d["structure"]["dt"] = 5e-5
    for node in d["structure"]["nodes"]:
        node["x"][1] = yc
    d["output"]["monitors"].append(monitor("vmax", "max_speed"))
    return d, yc


def beam_scene(end_time, dx=0.02):
    d = load(BEAM)
    d["fluid"]["dx"] = dx
    d["scene"]["end_time"] = end_time
    d["output"]["monitors"] += [monitor("inside", "fluid_inside_members")]
    return d


def static_tip(d):
    mat, sec = d["structure"]["materials"][0], d["structure"]["sections"][0]
    ei = mat["E"] * sec["depth"] * sec["width"] ** 3 / 12
    length = d["structure"]["nodes"][1]["x"][1] - d["structure"]["nodes"][0]["x"][1]
    return d["structure"]["loads"][0]["value"] * length ** 3 / (3 * ei)


def case_density(args):
    rows = []
    for ratio in args.ratios if "box" in args.bodies else ():
        d, yc = box_scene(ratio, args.end_time)
        out, m, wall = run(d, os.path.join(args.out, f"box_{ratio:g}"))
        nums = ""
        if m:
            y, t = m["y"], m["time"]
            late = t > 0.5 * t[-1]
            nums = (f"centre {y[late].mean() - yc:+.4f} m from start (+-{np.ptp(y[late]) / 2:.4f})"
                    f", vmax {m['vmax'].max():.3f} m/s, t_end {t[-1]:.3f} s")
        rows.append((f"free box rho_s/rho_w = {ratio:g}", out, nums, wall))
    for ratio in args.ratios if "post" in args.bodies else ():
        d = beam_scene(args.end_time)
        d["scene"]["name"] = f"post_{ratio:g}"
        d["structure"]["materials"][0]["rho"] = ratio * RHO_W
        rows.append(post_row(f"post rho_s/rho_w = {ratio:g}", d, args))
    return rows


def post_row(label, d, args):
    out, m, wall = run(d, os.path.join(args.out, d["scene"]["name"]))
    nums = ""
    if m:
        t, u = m["time"], m["tip_ux"]
        ramp = d["structure"]["loads"][0]["duration"]
        held = t >= ramp
        ref = static_tip(d)
        tip = f"tip {u[held].mean() / ref:.3f} x static" if held.any() else \
            f"tip max {np.abs(u).max() / ref:.3f} x static (load not at full)"
        nums = (f"{tip} ({ref * 1e3:.3g} mm), osc +-{np.ptp(u[held]) / 2 * 1e3 if held.any() else 0:.3g} mm, "
                f"vmax {m['max_speed'].max():.3f} m/s, t_end {t[-1]:.3f} s")
    return (label, out, nums, wall)


# ---- stiffness -------------------------------------------------------------------------------

def case_stiffness(args):
    rows = []
    for E in (1e5, 1e6, 7.93e7, 2.1e11):
        d = beam_scene(args.end_time)
        d["scene"]["name"] = f"post_E{E:.3g}".replace("+", "")
        mat = d["structure"]["materials"][0]
        d["structure"]["loads"][0]["value"] *= E / mat["E"]
        mat["E"] = E
        if E > 1e10:
            mat.update(rho=7850.0, nu=0.3)
        rows.append(post_row(f"post E = {E:.3g} Pa", d, args))
    return rows


# ---- HHT alpha in water -----------------------------------------------------------------------

def case_hht(args):
    rows = []
    for alpha in (-1.0 / 3.0, 0.0):
        d = beam_scene(args.end_time)
        d["scene"]["name"] = f"post_alpha{alpha:.3f}".replace("-", "m")
        d["structure"]["hht_alpha"] = alpha
        rows.append(post_row(f"post hht_alpha = {alpha:.3g}", d, args))
    return rows


# ---- adaptive dt under a violent impact ------------------------------------------------------

def case_impact(args):
    rows = []
    for mode in ("adaptive", "fixed"):
        d = load(QUICK)
        d["scene"].update(name=f"impact_{mode}", end_time=max(args.end_time, 0.6))
        d["fluid"].update(dx=0.01, dt_mode=mode)
        if mode == "adaptive":           # a coupling step of 4 x the paper's dt: the fluid's
            d["scene"]["dt"] = 2e-3      # own steps are set by its limits (timestep.py)
        d["output"]["monitors"] += [
            monitor("outside", "particles_outside"), monitor("pmax", "max_pressure"),
            monitor("vmax", "max_speed")]
        out, m, wall = run(d, os.path.join(args.out, f"impact_{mode}"))
        rgh = RHO_W * G * 0.3
        nums = ""
        if m:
            t = m["time"]
            nums = (f"outside {int(m['outside'].max())}, max p {m['pmax'].max() / rgh:.2f} rho g H "
                    f"(at t {t[np.argmax(m['pmax'])]:.3f} s), vmax {m['vmax'].max():.2f} m/s, "
                    f"t_end {t[-1]:.3f} s")
        rows.append((f"dam break on plate + wall, dt {mode} (scene.dt {d['scene']['dt']:g})",
                     out, nums, wall))
    return rows


# ---- long still-water run --------------------------------------------------------------------

def case_long(args):
    rows = []
    for vc in args.vc:
        d = beam_scene(args.steps * 5e-4)
        d["scene"]["name"] = f"still_vc_{'on' if vc else 'off'}"
        del d["structure"]["loads"]
        d["coupling"]["volume_correction"] = vc
        d["output"]["interval"] = max(d["scene"]["end_time"] / 10, 5e-4)
        d["output"]["monitors"] = [
            monitor("tip_ux", "node_displacement", node=2, dof="ux", every=10),
            monitor("max_speed", "max_speed", every=10),
            monitor("inside", "fluid_inside_members", every=10),
            monitor("p_floor", "pressure_probe", point=[0.05, 0.02], every=10),
            monitor("pe", "potential_energy", every=10), monitor("mass", "mass", every=10),
            monitor("vs", "solid_volume", every=10)]
        out, m, wall = run(d, os.path.join(args.out, d["scene"]["name"]))
        nums = ""
        if m:
            t = m["time"]
            first = t <= 0.1 * t[-1]
            # a level column of depth H: centre of mass at H / 2, so the surface moves by
            # twice the centre of mass, 2 PE / (M g)
            m["surface"] = 2 * m["pe"] / (m["mass"] * G)
            last = t >= 0.9 * t[-1]      # the probe swings +-1 kPa about its mean: compare means
            drift = {k: m[k][last].mean() - m[k][first].mean() for k in ("p_floor", "surface", "vs")}
            p_ref = RHO_W * G * (0.2 - 0.02)
            nums = (f"{len(m['time'])} rows to t {t[-1]:.2f} s: floor p {m['p_floor'][first].mean():.0f}"
                    f" Pa (rho g (H - z) {p_ref:.0f}, std {m['p_floor'].std():.0f}), drift "
                    f"{drift['p_floor']:+.1f} Pa; surface "
                    f"drift {drift['surface'] * 1e3:+.2f} mm; solid volume drift "
                    f"{drift['vs'] / m['vs'][0] * 100:+.3f} %; vmax {m['max_speed'].max():.3f} m/s")
            if out == "stable" and m["max_speed"].max() > STILL_SPEED:
                out = f"runs, but the still water heats up (vmax {m['max_speed'].max():.2f} m/s)"
        rows.append((f"still water {args.steps} steps, volume_correction {'on' if vc else 'off'}",
                     out, nums, wall))
    return rows


CASES = {"density": case_density, "stiffness": case_stiffness, "hht": case_hht,
         "impact": case_impact, "long": case_long}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default=",".join(CASES),
                    help=f"comma-separated, from {', '.join(CASES)}")
    ap.add_argument("--end-time", type=float, default=0.5,
                    help="simulated seconds of the density and stiffness cases [s]")
    ap.add_argument("--ratios", default=",".join(f"{r:g}" for r in RATIOS),
                    help="rho_s / rho_w of the density case, comma-separated")
    ap.add_argument("--bodies", default="box,post",
                    help="which members the density case runs: box, post or both")
    ap.add_argument("--steps", type=int, default=10000, help="steps of the long case")
    ap.add_argument("--vc", default="on,off",
                    help="coupling.volume_correction of the long case: on, off or both")
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "extremes"))
    args = ap.parse_args(argv)
    args.ratios = [float(r) for r in args.ratios.split(",")]
    args.bodies = args.bodies.split(",")
    args.vc = [v == "on" for v in args.vc.split(",")]
    rows = []
    for name in args.case.split(","):
        if name not in CASES:
            ap.error(f"--case: unknown {name!r}; choose from {', '.join(CASES)}")
        for row in CASES[name](args):
            print(f"{row[0]:<48} {row[1][:60]:<60} {row[3]:6.0f} s  {row[2]}", flush=True)
            rows.append(row)
    print()
    print(f"{'case':<48} outcome")
    for label, out, nums, wall in rows:
        print(f"{label:<48} {out}")
        if nums:
            print(f"{'':<48}   {nums}  [{wall:.0f} s wall]")


if __name__ == "__main__":
    main()
