"""Error against cost of the solver switches and the fidelity presets: one table, a CSV and one
plot per case.

    python benchmarks/tradeoff.py --quick                       # every case, short runs
    python benchmarks/tradeoff.py --case hydrostatic --quick    # one case (or a comma list)
    python benchmarks/tradeoff.py [--out runs/tradeoff] [--threads 1]

Cases, each with an error against a reference that is not the code itself:

* hydrostatic (configs/hydrostatic_2d.toml): L2 error of the pressure against rho g (H - z)
  at the end of the run (METHOD.md section 5), H the block's depth;
* taylor_green (configs/taylor_green_2d.toml): relative error of the kinetic-energy decay rate
  fitted to ln E_k against -8 pi^2 nu (u ~ exp(-8 pi^2 nu t), E_k ~ its square);
* cantilever (structure only, the steel cantilever of tests/structure_solver: L = 1 m,
  square 0.1 m): first bending frequency from the free vibration of its first mode (period
  from the tip's up-crossings) against Timoshenko's 80.90 Hz (METHOD.md section 5).

Switches (one at a time from the case's scene with the preset keys left at their defaults,
which are the 'standard' preset): fluid cases: Laplacian model, h_over_dx, PPE tolerance,
shifting on/off, spacing fluid.dx (3 levels); cantilever: elements (subsets), time steps per
period, Newton tolerance; both: the three presets (scene.fidelity).  Points that resolve to
the same parameters run once.  Every point runs in its own process (peak memory from its
rusage) after untimed warm-up processes per case (one per Laplacian model) that fill the numba
cache: cost = run seconds (the time loop after the first step, the plots' axis), ms per step
after the first step, the first step (construction and step 1), peak resident memory.  Fluid
threads: --threads (1 by default, for timings that the other users of the cores disturb least).

Not run yet (printed as "not run"): the dam-break front, paper case 1 and case 2, and the
cold-cache time to the first step.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import asdict, dataclass, field, replace

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # see benchmarks/fluid_step.py

import numpy as np  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from coupling.config import parse_scene  # noqa: E402
from coupling.fidelity import PRESETS, apply_fidelity  # noqa: E402

TIMOSHENKO_F1 = 80.90         # Hz, METHOD.md section 5 (tests/structure_solver)
FLUID_CASES = {"hydrostatic": "hydrostatic_2d", "taylor_green": "taylor_green_2d"}
TODO_CASES = ("dam_break_front", "case1_tip", "case2_frequency_drop")


@dataclass(frozen=True)
class Point:
    """One run: ``keys`` (dotted scene key -> value) over the case's base scene."""
    case: str
    switch: str
    label: str
    keys: dict = field(default_factory=dict)


@dataclass
class Result:
    point: Point
    error: float = math.nan
    wall_s: float = math.nan        # construction, first step and the time loop
    ms_per_step: float = math.nan
    first_step_s: float = math.nan
    steps: int = 0
    peak_mb: float = math.nan
    note: str = ""


# -- the points ---------------------------------------------------------------------------
def fluid_points(case: str, quick: bool) -> list[Point]:
    dx = {"hydrostatic": (0.02, 0.01, 0.2 / 30 if quick else 0.005),
          "taylor_green": (1 / 20, 1 / 30, 1 / 40) if quick else (1 / 30, 1 / 45, 1 / 60)}[case]
    pts = [Point(case, "laplacian", m, {"fluid.laplacian": m})
           for m in ("full_inverse", "corrected", "morris")]
    pts += [Point(case, "h_over_dx", f"{h:g}", {"fluid.h_over_dx": h}) for h in (1.3, 1.5, 2.0)]
    pts += [Point(case, "tolerance", f"{t:g}", {"fluid.pressure_solver.tolerance": t})
            for t in (1e-4, 1e-6, 1e-8)]
    pts += [Point(case, "shifting", s, {"fluid.shifting.enabled": s == "on"})
            for s in ("on", "off")]
    pts += [Point(case, "spacing", f"dx={d:.4g}", {"fluid.dx": d}) for d in dx]
    return pts + [Point(case, "preset", p, {"scene.fidelity": p}) for p in PRESETS]


def cantilever_points(quick: bool) -> list[Point]:
    pts = [Point("cantilever", "elements", f"{2 * n}", {"subsets": n}) for n in (2, 4, 6)]
    pts += [Point("cantilever", "steps_per_period", f"{n}", {"steps_per_period": n})
            for n in (20, 40, 80)]
    pts += [Point("cantilever", "newton_tolerance", f"{t:g}", {"structure.newton_tolerance": t})
            for t in (1e-6, 1e-8, 1e-10)]
    return pts + [Point("cantilever", "preset", p, {"scene.fidelity": p}) for p in PRESETS]


def set_key(data: dict, key: str, value):
    node = data
    *head, last = key.split(".")
    for part in head:
        node = node.setdefault(part, {})
    node[last] = value


def pop_key(data: dict, key: str):
    node = data
    *head, last = key.split(".")
    for part in head:
        node = node.get(part, {})
    node.pop(last, None)


def fluid_scene(point: Point, quick: bool, threads: int):
    """The case's scene with the preset keys removed (defaults = 'standard'), the point's keys
    set, end time shortened with ``quick``; built by coupling.config like any scene file."""
    with open(os.path.join(ROOT, "configs", FLUID_CASES[point.case] + ".toml"), "rb") as fh:
        data = tomllib.load(fh)
    for key in {k for keys in PRESETS.values() for k in keys}:
        pop_key(data, key)
    if quick:
        data["scene"]["end_time"] = {"hydrostatic": 0.15, "taylor_green": 0.3}[point.case]
    data["fluid"]["threads"] = threads
    for k, v in point.keys.items():
        set_key(data, k, v)
    return parse_scene(data, source=point.case)


def cantilever_setup(point: Point):
    """(StructureParams, steps per period): the example cantilever, Newton tolerance from the
    point or from the preset of ``scene.fidelity`` (coupling.fidelity, as a scene applies it)."""
    from structure_solver.asi_gauss.examples import cantilever
    data = {"scene": {}, "structure": {}}
    for k, v in point.keys.items():
        if "." in k:
            set_key(data, k, v)
    data, _ = apply_fidelity(data)
    p = cantilever(subsets=point.keys.get("subsets", 4))
    if "newton_tolerance" in data["structure"]:
        p = replace(p, newton_tolerance=data["structure"]["newton_tolerance"])
    return p, point.keys.get("steps_per_period", 40)


def signature(point: Point, quick: bool, threads: int) -> str:
    if point.case == "cantilever":
        p, n = cantilever_setup(point)
        return repr((p, n))
    s = fluid_scene(point, quick, threads)
    return repr((s.fluid, s.scene.end_time, s.scene.dt))


# -- one run (in its own process) -------------------------------------------------------------
def run_fluid(point: Point, quick: bool, threads: int) -> dict:
    from fluid_solver.solver import FluidSolver
    s0 = time.perf_counter()
    scene = fluid_scene(point, quick, threads)
    sc, F = scene.scene, scene.fluid
    s = FluidSolver(params=F, dimension=sc.dimension, gravity=sc.gravity, dt=sc.dt)
    t, ek = [0.0], [s.monitor("kinetic_energy")]
    s.advance()
    first = time.perf_counter() - s0
    t1 = time.perf_counter()
    steps = 1
    while s.time < sc.end_time - 1e-9:
        s.advance()
        steps += 1
        t.append(s.time)
        ek.append(s.monitor("kinetic_energy"))
    loop = time.perf_counter() - t1
    if point.case == "hydrostatic":
        x, p = s.x[:s.n_fluid], s.p[:s.n_fluid]
        depth = max(b.upper[-1] for b in F.blocks)
        exact = F.rho0 * abs(sc.gravity[-1]) * (depth - x[:, -1])
        error = float(np.linalg.norm(p - exact) / np.linalg.norm(exact))
    else:
        rate = 0.5 * np.polyfit(t, np.log(ek), 1)[0]
        exact = -8.0 * np.pi ** 2 * F.nu
        error = float(abs(rate / exact - 1.0))
    return dict(error=error, wall_s=first + loop, ms_per_step=1e3 * loop / max(steps - 1, 1),
                first_step_s=first, steps=steps)


def run_cantilever(point: Point, quick: bool) -> dict:
    from structure_solver.asi_gauss.solver import AsiGaussSolver
    s0 = time.perf_counter()
    params, per = cantilever_setup(point)
    periods = 5 if quick else 20
    dt = 1.0 / TIMOSHENKO_F1 / per
    s = AsiGaussSolver(params=params, dimension=2, gravity=(0.0, 0.0), dt=dt)
    f, V = s.natural_frequencies(6, modes=True)
    bending = np.flatnonzero(np.abs(V[:, :, 1]).max(axis=1) > np.abs(V[:, :, 0]).max(axis=1))
    m = int(bending[0])
    shape = V[m] / np.abs(V[m][:, 1]).max()
    s.set_initial_velocity(shape * 2 * np.pi * f[m] * 1e-5)       # tip amplitude 1e-5 m
    ext = np.zeros((s.model.n_nodes, 6))
    tip, first, t1 = [0.0], 0.0, 0.0
    n = int(round(periods * per))
    for k in range(n):
        s.step((k + 1) * dt, ext)
        s.commit()
        tip.append(s.displacements()[1, 1])
        if k == 0:
            first, t1 = time.perf_counter() - s0, time.perf_counter()
    loop = time.perf_counter() - t1
    u = np.array(tip)
    # up-crossings of the tip history (it starts at 0 moving up: the first is at t = 0)
    k = np.flatnonzero((u[:-1] < 0) & (u[1:] >= 0))
    tc = (k + u[k] / (u[k] - u[k + 1])) * dt
    freq = (len(tc) - 1) / (tc[-1] - tc[0])
    return dict(error=float(abs(freq / TIMOSHENKO_F1 - 1.0)), wall_s=first + loop,
                ms_per_step=1e3 * loop / max(n - 1, 1), first_step_s=first, steps=n)


def worker(spec: dict):
    point = Point(**spec["point"])
    out = run_cantilever(point, spec["quick"]) if point.case == "cantilever" else \
        run_fluid(point, spec["quick"], spec["threads"])
    print("RESULT " + json.dumps(out))


def measure(point: Point, quick: bool, threads: int) -> Result:
    """Run ``point`` in a child process; its peak memory from the child's own rusage."""
    spec = json.dumps({"point": asdict(point), "quick": quick, "threads": threads})
    with tempfile.TemporaryFile("w+") as fo, tempfile.TemporaryFile("w+") as fe:
        proc = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--worker", spec],
                                stdout=fo, stderr=fe, text=True, cwd=ROOT)
        _, status, usage = os.wait4(proc.pid, 0)     # reaps it: Popen.wait would lose rusage
        proc.returncode = os.waitstatus_to_exitcode(status)
        fo.seek(0), fe.seek(0)
        out, err = fo.read(), fe.read()
    res = Result(point)
    line = [x for x in out.splitlines() if x.startswith("RESULT ")]
    if proc.returncode != 0 or not line:
        res.note = "failed: " + (err.strip().splitlines() or ["no output"])[-1][:120]
        return res
    for k, v in json.loads(line[-1][7:]).items():
        setattr(res, k, v)
    res.peak_mb = usage.ru_maxrss / 1024                 # kB on Linux
    return res


# -- table, CSV, plot ---------------------------------------------------------------------------
def run_s(r: Result) -> float:
    """Seconds of the time loop after the first step (which may compile kernels)."""
    return r.ms_per_step * max(r.steps - 1, 1) / 1e3


def print_table(rows: list[Result]):
    print(f"{'case':<13} {'switch':<17} {'point':<13} {'error':>10} {'run s':>8} "
          f"{'ms/step':>8} {'1st s':>6} {'steps':>6} {'peak MB':>8}  note")
    for r in rows:
        p = r.point
        print(f"{p.case:<13} {p.switch:<17} {p.label:<13} {r.error:>10.3e} {run_s(r):>8.2f} "
              f"{r.ms_per_step:>8.2f} {r.first_step_s:>6.2f} {r.steps:>6} {r.peak_mb:>8.0f}  "
              f"{r.note}")


def write_csv(path: str, rows: list[Result]):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "switch", "point", "keys", "error", "run_s", "wall_s",
                    "ms_per_step", "first_step_s", "steps", "peak_mb", "note"])
        for r in rows:
            p = r.point
            w.writerow([p.case, p.switch, p.label, json.dumps(p.keys), r.error, run_s(r),
                        r.wall_s, r.ms_per_step, r.first_step_s, r.steps, r.peak_mb, r.note])


def plot_case(path: str, case: str, rows: list[Result]):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 5))
    switches = [s for s in dict.fromkeys(r.point.switch for r in rows) if s != "preset"]
    for k, sw in enumerate(switches):
        pts = [r for r in rows if r.point.switch == sw and r.error > 0 and run_s(r) > 0]
        ax.plot([run_s(r) for r in pts], [r.error for r in pts], "o-", color=f"C{k}", label=sw)
        for r in pts:
            ax.annotate(r.point.label, (run_s(r), r.error), fontsize=7, color=f"C{k}",
                        xytext=(3, 3), textcoords="offset points")
    for r in rows:
        if r.point.switch == "preset" and r.error > 0 and run_s(r) > 0:
            ax.plot(run_s(r), r.error, "*", ms=16, mfc="none", mec="k")
            ax.annotate(r.point.label, (run_s(r), r.error), fontsize=9, weight="bold",
                        xytext=(6, -10), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("cost: run seconds (time loop after the first step)")
    ax.set_ylabel({"hydrostatic": "L2 pressure error vs rho g (H - z)",
                   "taylor_green": "|decay rate / analytic - 1|",
                   "cantilever": "|f1 / Timoshenko - 1|"}[case])
    ax.set_title(f"{case}: error against cost (stars: presets)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default="hydrostatic,taylor_green,cantilever",
                    help="comma list of: " + ", ".join((*FLUID_CASES, "cantilever", *TODO_CASES)))
    ap.add_argument("--quick", action="store_true", help="short runs, coarser spacing levels")
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "tradeoff"))
    ap.add_argument("--threads", type=int, default=1, help="fluid.threads of every run")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return worker(json.loads(args.worker))
    cases = [c.strip() for c in args.case.split(",") if c.strip()]
    known = (*FLUID_CASES, "cantilever", *TODO_CASES)
    bad = [c for c in cases if c not in known]
    if bad:
        ap.error(f"--case: unknown {bad}; choose from {list(known)}")
    os.makedirs(args.out, exist_ok=True)
    rows: list[Result] = []
    for case in cases:
        if case in TODO_CASES:
            print(f"{case}: not run (TODO, issue 26 item 1)")
            continue
        pts = cantilever_points(args.quick) if case == "cantilever" else \
            fluid_points(case, args.quick)
        for p in pts[:3] if case != "cantilever" else pts[:1]:
            measure(p, args.quick, args.threads)   # warm-up: every Laplacian's kernels compiled
        done: dict[str, Result] = {}
        case_rows = []
        for p in pts:
            sig = signature(p, args.quick, args.threads)
            if sig not in done:
                done[sig] = measure(p, args.quick, args.threads)
                r = done[sig]
            else:
                r = replace(done[sig], point=p, note="same run as " + done[sig].point.switch
                            + "=" + done[sig].point.label)
            case_rows.append(r)
            print(f"  {case} {p.switch}={p.label}: error {r.error:.3e}, {run_s(r):.2f} s "
                  f"{r.note}", flush=True)
        plot_case(os.path.join(args.out, f"{case}.png"), case, case_rows)
        rows += case_rows
    print()
    print_table(rows)
    write_csv(os.path.join(args.out, "tradeoff.csv"), rows)
    print(f"\nwrote {args.out}/tradeoff.csv and one plot per case ({args.out}/<case>.png)")


if __name__ == "__main__":
    main()
