"""How the fluid scheme behaves over runs that differ only by small perturbations: one command,
its tables.

    python benchmarks/robustness.py [--models full_inverse,morris] [--impact] [--weak-coupling W]
                                    [--peak-gradient] [--runup]

A coarse free-surface flow that hits walls is chaotic: a change of dt by 5 % or a rounding
change moves its splashes, and a defect that shows in one run in ten is missed by a test of
one run.  This runs families of such runs and prints, per run, what the regression tests of
tests/fluid_solver/test_dam_break_robust.py bound:

* ``beach``: the coarse dam break up a 25-degree beach (column 0.25 x 0.3 m, dx 0.025 m, the
  test's scene) for dt = 1e-3, 0.95e-3, 0.9e-3 s: the mean mechanical energy gain over
  t sqrt(2g/L) = 8-9 and the largest (the flow can only lose energy), the run-up tip at t* = 6
  and 9, and the particles the safety net puts back per step (~20 s);
* ``dam break``: the coarse dam break in a 1 x 0.5 m tank to t* = 12, through the wall impact
  and the splash, for dt, PPE tolerance and column height perturbed: the largest speed before
  and after t* = 7 (the test bounds them by 6.07 and 7.3 m/s) or the blow-up (~1.5 min);
* with ``--impact``, ``wall impact``: the beach scene's tank without the slope at its dx 0.01 m
  (configs/beach_runup_2d.toml), adaptive dt with cfl 0.17-0.22, to 1.5 s: the energy change,
  the highest point reached, the safety net's work, or the blow-up (~2.5 min);
* ``--runup`` instead: the beach with full_inverse at dx = H/12, H/24, H/48 (dt with dx), the
  highest particle by t* = 4, 6, 8 and the energy change then (~4 min).

Measured (2 cores, 100 s with ``--impact``): beach gains 3.2-4.8 % mean, 4.9-5.3 % largest
with full_inverse, -0.9 to 8.2 % and 4.7-10.5 % with morris (dt 0.9e-3: at t* = 7.8 a
particle in the left floor corner took 33-51 kPa and its own pressure drove it into the
floor at 3 m/s, the mechanism of the thin-film kicks in the issue notes); every dam
break below the speed bounds (at most 4.5 and 6.4 m/s); the wall impact loses 26-30 % by
1.5 s, tips 0.68-1.07 m, 6-7 clamps per step, no blow-up.  With ``--weak-coupling 0``: beach
5.5-9.8 % mean, 7.1-15.1 % largest (full_inverse), 4.7-7.5 / 7.1-8.1 % (morris), run-up tips
at t* = 6 0.52 m (0.46-0.52 with the rows), wall-impact tips 0.56-0.76 m, no dam-break bound
broken.  Before walls.SHIFT_FLOOR the wall
impact blew up at cfl 0.22, put back 12-14 particles per step, and the full_inverse beach's
largest gains were 4-13 %.  With ``--peak-gradient``: beach -0.1 / 3.6 / -1.9 % mean, 4.1-4.2 %
largest (full_inverse), -2.6 / -0.5 / -0.2 and 4.0-4.2 % (morris), 1.5-2.5 clamps per step
(2.5-4.0 without), tips at t* = 6 0.44-0.47 m; dam breaks at most 4.5 and 4.1 m/s; wall
impact 5-6 clamps per step, tops 0.62-1.29 m.  ``--runup`` (tip at t* = 6 / 8): H/12 0.469 /
0.589 m, H/24 0.526 / 0.651, H/48 0.623 / 0.733, energy +1 to +4 %; with ``--peak-gradient``
0.436 / 0.508, 0.497 / 0.604, 0.531 / 0.651, -0.6 to +2.8 %.  A frictionless shoreline
starting at the Ritter front speed 2 sqrt(g H) rises 2 H = 0.60 m.
"""
from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from fluid_solver.params import (BlockParams, FluidParams, PressureSolverParams,  # noqa: E402
                                 TankParams, WallParams)
from fluid_solver.solver import FluidBlowUp, FluidSolver  # noqa: E402

L, H, G = 0.25, 0.3, 9.81
TREF = np.sqrt(2 * G / L)            # t* = t sqrt(2g/L)
SLOPE = np.tan(np.radians(25.0))


OVERRIDES = {}                       # FluidParams fields set from the command line


def _solver(dx, model, tank, walls=(), height=H, dt=1e-3, **kw):
    params = FluidParams(dx=dx, laplacian=model, tank=TankParams(lower=(0.0, 0.0), upper=tank),
                         walls=walls, blocks=(BlockParams(lower=(0.0, 0.0), upper=(L, height)),),
                         **kw, **OVERRIDES)
    return FluidSolver(params=params, dimension=2, gravity=(0.0, -G), dt=dt)


def beach(model, dt):
    s = _solver(0.025, model, (2.0, 1.0), (WallParams(points=((0.5, 0.0), (2.0, 1.5 * SLOPE))),),
                dt=dt)
    e0 = s.monitor("mechanical_energy")
    late, top, tip6 = [], 0.0, None
    gain_max = -np.inf
    while s.time * TREF < 9.0:
        s.advance()
        gain = s.monitor("mechanical_energy") / e0 - 1.0
        gain_max = max(gain_max, gain)
        top = max(top, float(s.x[:s.n_fluid, 1].max()))
        if tip6 is None and s.time * TREF >= 6.0:
            tip6 = top
        if s.time * TREF >= 8.0:
            late.append(gain)
    return (f"{model:13s} dt {dt:.3g}  gain t*8-9 {100 * np.mean(late):5.1f} %  largest "
            f"{100 * gain_max:5.1f} %  tip t*6 {tip6:.3f} m  t*9 {top:.3f} m  clamps/step "
            f"{s.monitor('wall_clamps') / s.step_index:4.1f}")


def runup(dx):
    s = _solver(dx, "full_inverse", (2.0, 1.0),
                (WallParams(points=((0.5, 0.0), (2.0, 1.5 * SLOPE))),), dt=1e-3 * dx / 0.025)
    e0 = s.monitor("mechanical_energy")
    top, marks, out = 0.0, [4.0, 6.0, 8.0], []
    while s.time * TREF < 8.0:
        s.advance()
        top = max(top, float(s.x[:s.n_fluid, 1].max()))
        if s.time * TREF >= marks[0]:
            gain = 100 * (s.monitor("mechanical_energy") / e0 - 1.0)
            out.append(f"t*{marks.pop(0):.0f} {top:.3f} m ({gain:+.1f} %)")
    return (f"H/{H / dx:<4.0f} " + "  ".join(out)
            + f"  clamps/step {s.monitor('wall_clamps') / s.step_index:4.1f}")


def dam_break(model, dt=1e-3, tolerance=None, height=H):
    kw = {} if tolerance is None else {"pressure_solver": PressureSolverParams(tolerance=tolerance)}
    s = _solver(0.025, model, (1.0, 0.5), height=height, dt=dt, **kw)
    impact = splash = 0.0
    status = "ok"
    try:
        while s.time * TREF < 12.0:
            s.advance()
            speed = float(np.linalg.norm(s.v[:s.n_fluid], axis=1).max())
            if s.time * TREF <= 7.0:
                impact = max(impact, speed)
            else:
                splash = max(splash, speed)
    except FluidBlowUp as e:
        status = f"BLOW-UP at t* = {s.time * TREF:.2f}: {str(e)[:60]}"
    label = f"dt {dt:.3g}" if tolerance is None and height == H else (
        f"tol {tolerance:g}" if tolerance is not None else f"H {height:g} m")
    return (f"{model:13s} {label:12s} max speed t* <= 7 {impact:5.2f}  t* > 7 {splash:5.2f} m/s"
            f"  {status}")


def wall_impact(model, cfl):
    s = _solver(0.01, model, (2.5, 1.2), dt=1e-3, dt_mode="adaptive", cfl=cfl)
    e0 = s.monitor("mechanical_energy")
    top, status = 0.0, "ok"
    try:
        while s.time < 1.5 - 1e-9:
            s.advance()
            top = max(top, float(s.x[:s.n_fluid, 1].max()))
    except FluidBlowUp as e:
        status = f"BLOW-UP at t = {s.time:.3f} s: {str(e)[:60]}"
    return (f"{model:13s} cfl {cfl:.2f}  energy {100 * (s.monitor('mechanical_energy') / e0 - 1):6.1f} %"
            f"  top {top:.3f} m  steps {s.step_index}  clamps/step "
            f"{s.monitor('wall_clamps') / max(s.step_index, 1):4.1f}  {status}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", default="full_inverse,morris", help="comma list of Laplacian models")
    ap.add_argument("--impact", action="store_true", help="also the dx 0.01 wall impact")
    ap.add_argument("--weak-coupling", type=float, default=None,
                    help="fluid.weak_coupling for every run (0: off)")
    ap.add_argument("--peak-gradient", action="store_true",
                    help="fluid.peak_gradient = true for every run")
    ap.add_argument("--runup", action="store_true",
                    help="only the beach's run-up over dx 0.025, 0.0125, 0.00625 (~4 min)")
    args = ap.parse_args(argv)
    if args.weak_coupling is not None:
        OVERRIDES["weak_coupling"] = args.weak_coupling
    if args.peak_gradient:
        OVERRIDES["peak_gradient"] = True
    if args.runup:
        print("beach run-up over dx, full_inverse, dt 1e-3 x dx / 0.025 m (highest particle so "
              "far; a frictionless shoreline rises 2 H = 0.60 m):")
        for dx in (0.025, 0.0125, 0.00625):
            print("  " + runup(dx), flush=True)
        return
    models = args.models.split(",")
    print("beach, dx 0.025 m (the flow can only lose energy):")
    for m in models:
        for dt in (1e-3, 0.95e-3, 0.9e-3):
            print("  " + beach(m, dt), flush=True)
    print("dam break, dx 0.025 m, to t* = 12 (test bounds: 6.07 and 7.3 m/s):")
    for m in models:
        for kw in ({}, {"dt": 0.95e-3}, {"dt": 0.9e-3}, {"tolerance": 1e-5}, {"tolerance": 1e-7},
                   {"height": 0.275}, {"height": 0.325}):
            print("  " + dam_break(m, **kw), flush=True)
    if args.impact:
        print("wall impact, dx 0.01 m, adaptive dt, to 1.5 s:")
        for cfl in (0.17, 0.18, 0.19, 0.2, 0.21, 0.22):
            print("  " + wall_impact(models[0], cfl), flush=True)


if __name__ == "__main__":
    main()
