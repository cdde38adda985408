"""The ``pms-fsi`` command: run, check and describe scenes; plot, export and inspect runs.

    pms-fsi run scene.toml [--set KEY=VALUE ...] [--out DIR] [--end-time T] [--quiet]
    pms-fsi run --restart RUN_DIR [--end-time T]
    pms-fsi check scene.toml [--set KEY=VALUE ...]
    pms-fsi describe [SECTION | KEY]
    pms-fsi plot RUN [MONITOR ...] [--out DIR] [--follow]
    pms-fsi export RUN (--csv | --frames) [--out DIR]
    pms-fsi info RUN

Also ``python -m coupling.command ...``; ``python launch.py scene.toml`` is ``run``.  Exit
codes: 0 done, 1 the run or a plot failed, 2 bad input (an invalid scene or ``--set``, a
folder that is not a run, an unknown monitor or key).
"""
from __future__ import annotations

import argparse
import dataclasses
import difflib
import json
import os
import re
import signal
import sys
import textwrap
import time
import typing
import uuid

from .config import Scene, load_scene
from .schema import ConfigError

#: the source tree (its root goes on the solver processes' PYTHONPATH)
SOURCE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: seconds between re-reads of a run followed by ``plot --follow``
FOLLOW_INTERVAL = 5.0


# -- run ----------------------------------------------------------------------------------
def _restart_inputs(run_dir, scene_path, out, end_time, overrides):
    """(checkpoint, scene path, end_time, overrides) of ``--restart RUN_DIR``: the scene file,
    ``--set`` and ``--end-time`` of the run unless given anew (a later ``--set`` wins)."""
    from .checkpoint import latest

    ck = latest(run_dir)
    if out is not None and os.path.abspath(out) != os.path.abspath(run_dir):
        raise ConfigError(f"--out {out}: a restart continues in its run folder {run_dir}")
    rec = ck.record.get("launch", {})
    return (ck, scene_path or rec.get("scene_path"),
            end_time if end_time is not None else rec.get("end_time"),
            list(rec.get("overrides", [])) + list(overrides))


def launch(scene_path: str | None, *, out: str | None = None, end_time: float | None = None,
           quiet: bool = False, overrides=(), restart: str | None = None) -> int:
    """Validate the scene, start the coordinator and the solver processes it declares, and
    supervise them; returns 0 only if every process succeeded (``launch.py`` and ``run``).
    ``restart``: a run folder to continue from its latest checkpoint (coupling/checkpoint.py)."""
    from .checkpoint import RestartError, check_restart
    from .supervisor import Supervisor, free_ports, interrupt_on

    # Ctrl-C stops the run even when started from a background job of a non-interactive
    # shell (which starts it with SIGINT ignored); SIGTERM stops it the same way (exit 143)
    interrupt_on(signal.SIGINT)
    interrupt_on(signal.SIGTERM)
    changed = []
    try:
        if restart is not None:
            ck, scene_path, end_time, overrides = _restart_inputs(restart, scene_path, out,
                                                                  end_time, overrides)
            out = restart
        scene = load_scene(scene_path, end_time=end_time, overrides=overrides)
        if restart is not None:
            changed = check_restart(ck, scene)
    except ConfigError as e:
        print(f"config error: {e}", file=sys.stderr)
        return 2
    except RestartError as e:
        print(f"restart refused: {e}", file=sys.stderr)
        return 2
    out = out or os.path.join("runs", scene.scene.name)
    os.makedirs(out, exist_ok=True)
    summary_path = os.path.join(out, "summary.json")
    if os.path.exists(summary_path):   # an earlier run's: read as this run's if it wrote none
        os.remove(summary_path)
    sup = Supervisor(quiet=quiet, log=os.path.join(out, "run.log"),
                     log_mode="a" if restart is not None else "w")
    if restart is not None:
        sup.note(f"restart of {out} from its checkpoint at step {ck.step} (t = {ck.time:g} s)"
                 + "".join(f"; changed (allowed): {c}" for c in changed))
    for text in scene.warnings():
        sup.note(f"warning: {text}", stream=sys.stderr)
    run_id = f"{scene.scene.name}-{uuid.uuid4().hex[:8]}"
    names = ("coordinator",) + scene.participants
    tp = scene.transport
    endpoint_args = []
    if tp.mode == "peer":
        given = {n: getattr(tp, n) for n in names if getattr(tp, n)}
        ports = iter(free_ports(len(names)))
        for n in names:
            ep = given.get(n) or f"tcp/127.0.0.1:{next(ports)}"
            endpoint_args += ["--endpoint", f"{n}={ep}"]
    common = [os.path.abspath(scene_path), "--run-id", run_id] + endpoint_args
    if end_time is not None:
        common += ["--end-time", repr(end_time)]
    for item in overrides:
        common += ["--set", item]
    sup.note(f"scene {scene.scene.name!r}: {', '.join(scene.participants)}; "
             f"{scene.n_steps} steps of {scene.scene.dt:g} s; output in {out}"
             + (f"; --set {' '.join(overrides)}" if overrides else ""), show=not quiet)
    env = {"PYTHONPATH": SOURCE + os.pathsep + os.environ.get("PYTHONPATH", "")}
    py = sys.executable
    try:
        sup.start("coordinator", [py, "-m", "coupling.coordinator"] + common + ["--out", out]
                  + (["--restart"] if restart is not None else []), env)
        for name in scene.participants:
            sup.start(name, [py, "-m", f"{name}_solver"] + common, env)
        code = sup.wait()
        if os.path.exists(summary_path):
            with open(summary_path) as fh:
                s = json.load(fh)
            sup.note(f"{s.get('status')}: {s.get('steps')} steps, "
                     f"t = {s.get('simulated_time', 0):.4g} s, "
                     f"wall {s.get('wall_seconds', 0):.1f} s -> {out}")
            if s.get("status") != "ok" and code == 0:
                code = 1
        if code != 0:
            sup.note(f"run failed: {sup.failure or 'see the log above'}"
                     + (f" ({sup.context})" if sup.context else ""), stream=sys.stderr)
    finally:
        sup.close_log()
    return code


def cmd_run(args) -> int:
    if args.scene is None and args.restart is None:
        print("error: pms-fsi run needs a scene file (or --restart RUN_DIR)", file=sys.stderr)
        return 2
    return launch(args.scene, out=args.out, end_time=args.end_time, quiet=args.quiet,
                  overrides=args.set, restart=args.restart)


# -- check --------------------------------------------------------------------------------
def scene_counts(scene: Scene) -> dict[str, str]:
    """The resolved scene in a few lines (for ``check``): what would run, and how big."""
    import numpy as np

    s = scene.scene
    rows = {"dimension": str(s.dimension),
            "processes": ", ".join(("coordinator",) + scene.participants)}
    model = None
    if scene.structure is not None:
        from structure_solver.model import build_frame_model

        model = build_frame_model(scene.structure, s.dimension)
    if scene.fluid is not None:
        from fluid_solver.particles import build_lattice

        n = build_lattice(scene.fluid, s.dimension, np.asarray(s.gravity, dtype=float)).x.shape[0]
        text = f"{n} fluid (dx = {scene.fluid.dx:g} m)"
        if model is not None:
            from structure_solver.member_particles import generate_member_particles

            wet = [m.id for m in scene.structure.members if m.particles]
            if wet:
                ns = generate_member_particles(model, scene.fluid.dx, members=wet).n
                text += (f", {ns} solid on the members (the fluid particles where they "
                         f"stand are removed)")
        rows["particles"] = text
    if model is not None:
        rows["elements"] = (f"{model.n_elements} beam elements, {model.n_nodes} nodes "
                            f"({scene.structure.solver})")
    rows["steps"] = f"{scene.n_steps} of dt = {s.dt:g} s to end_time = {s.end_time:g} s"
    mons = [m.name for m in scene.output.monitors]
    rows["output"] = (f"every {scene.output.interval:g} s; "
                      + (f"{len(mons)} monitor{'s' * (len(mons) > 1)}: {', '.join(mons)}" if mons
                         else "no monitors"))
    return rows


def cmd_check(args) -> int:
    try:
        scene = load_scene(args.scene, end_time=args.end_time, overrides=args.set)
    except ConfigError as e:
        print(f"config error: {e}", file=sys.stderr)
        return 2
    for text in scene.warnings():
        print(f"warning: {text}", file=sys.stderr)
    print(f"scene {scene.scene.name!r} ({args.scene}) is valid")
    for k, v in scene_counts(scene).items():
        print(f"  {k:<11} {v}")
    return 0


# -- describe -----------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class KeyDoc:
    """One scene key: its path (``fluid.blocks[].upper`` for an array of tables' key)."""
    path: str
    type: str
    default: str
    range: str
    unit: str
    doc: str
    why: str


_UNIT = re.compile(r"(?<!\[)\[([A-Za-z0-9/^*\- ]{1,16})\](?!\])")


def _toml_text(v) -> str:
    if v is None:
        return "(none)"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_toml_text(x) for x in v) + "]"
    return repr(v)


def _type_text(tp) -> str:
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) is tuple:
        inner = _type_text(args[0]) if args else "value"
        return f"array of {inner}" if len(args) <= 1 or args[-1] is Ellipsis else \
            "array of " + ", ".join(_type_text(a) for a in args)
    if args:
        return " or ".join(_type_text(a) for a in args)
    return getattr(tp, "__name__", str(tp))


def scene_keys(cls=Scene, prefix: str = "") -> list[KeyDoc]:
    """Every key of a scene file, in file order, with its field metadata."""
    out = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        path = f"{prefix}.{f.name}" if prefix else f.name
        inner = [a for a in (typing.get_args(tp) or (tp,)) if a is not type(None)]
        if typing.get_origin(tp) is tuple and inner and dataclasses.is_dataclass(inner[0]):
            out += scene_keys(inner[0], path + "[]")
            continue
        nested = [a for a in inner if dataclasses.is_dataclass(a)]
        if nested:
            out += scene_keys(nested[0], path)
            continue
        m = f.metadata
        if f.default is not dataclasses.MISSING:
            default = _toml_text(f.default)
        elif f.default_factory is not dataclasses.MISSING:
            default = _toml_text(f.default_factory())
        else:
            default = "(required)"
        rng = " and ".join(f"{op} {m[k]}" for k, op in (("gt", ">"), ("ge", ">="), ("lt", "<"),
                                                           ("le", "<=")) if k in m)
        if "choices" in m:
            rng = "one of " + ", ".join(map(str, m["choices"]))
        if m.get("length") is not None:
            n = "one per axis" if m["length"] == "dim" else f"{m['length']} components"
            rng = (rng + "; " if rng else "") + n
        doc = m.get("doc", "")
        unit = m.get("unit") or next(iter(_UNIT.findall(doc)), "")
        out.append(KeyDoc(path=path, type=_type_text(tp), default=default, range=rng,
                          unit=unit, doc=doc, why=m.get("why", "")))
    return out


def _bare(path: str) -> str:
    """A key path without array brackets or indexes: fluid.blocks.0.upper -> fluid.blocks.upper."""
    path = path.strip().strip("[]").replace("]].", ".")
    return re.sub(r"\[\d*\]|\.\d+(?=\.|$)", "", path)


def _short(text: str, width: int) -> str:
    """``text`` cut at a word boundary to at most ``width`` characters ("..." when cut)."""
    return text if len(text) <= width else textwrap.shorten(text, width, placeholder=" ...")


def describe_lines(keys: list[KeyDoc]) -> list[str]:
    """One aligned line per key: key, unit, default, range, short text."""
    cols = [(k.path, k.unit and f"[{k.unit}]", k.default,
             k.range if len(k.range) <= 40 else f"one of {k.range.count(',') + 1} choices "
                                                f"(describe KEY)", _short(k.doc, 100))
            for k in keys]
    head = ("key", "unit", "default", "range", "meaning")
    width = [min(max(len(c[i]) for c in cols + [head]), cap)
             for i, cap in enumerate((44, 10, 16, 40))]
    fmt = "  ".join(f"{{:<{w}}}" for w in width) + "  {}"
    return [fmt.format(*head)] + [fmt.format(*c) for c in cols]


def describe_key(k: KeyDoc) -> str:
    wrap = textwrap.TextWrapper(width=88, initial_indent="  ", subsequent_indent="  ")
    lines = [k.path, f"  type     {k.type}", f"  unit     {k.unit or '-'}",
             f"  default  {k.default}", f"  range    {k.range or '-'}", ""]
    lines += wrap.wrap(k.doc or "(no description)")
    if k.why:
        lines += ["", "  why:"] + wrap.wrap(k.why)
    return "\n".join(lines)


def cmd_describe(args) -> int:
    keys = scene_keys()
    if not args.what:
        print("\n".join(describe_lines(keys)))
        return 0
    want = _bare(args.what)
    exact = [k for k in keys if _bare(k.path) == want]
    if exact:
        print(describe_key(exact[0]))
        return 0
    section = [k for k in keys if _bare(k.path).startswith(want + ".")]
    if section:
        print("\n".join(describe_lines(section)))
        return 0
    names = sorted({_bare(k.path) for k in keys} | {_bare(k.path).rsplit(".", 1)[0] for k in keys})
    near = difflib.get_close_matches(want, names, n=3, cutoff=0.6)
    hint = f"; did you mean {', '.join(repr(n) for n in near)}?" if near else ""
    print(f"describe: no scene key or section {args.what!r}{hint} (sections: scene, fluid, "
          f"structure, coupling, output, transport)", file=sys.stderr)
    return 2


# -- runs: info, export, plot ---------------------------------------------------------------
def _open_run(path: str):
    """(Run, state), or None after printing why ``path`` is not a run."""
    from .results import NotARun, Run

    try:
        run = Run(path)
    except NotARun as e:
        print(f"error: {e}", file=sys.stderr)
        return None
    return run, run.state()


def _early_note(state) -> None:
    if not state.complete:
        print(f"note: {state.describe()}; using what is there", file=sys.stderr)


def _table(rows, head=None) -> list[str]:
    rows = [tuple(str(c) for c in r) for r in rows]
    allrows = ([tuple(head)] if head else []) + rows
    width = [max(len(r[i]) for r in allrows) for i in range(len(allrows[0]))]
    fmt = "  ".join(f"{{:<{w}}}" for w in width[:-1]) + "  {}"
    return ["  " + fmt.format(*r).rstrip() for r in allrows]


def _fmt(v: float) -> str:
    return f"{v:.6g}"


def cmd_info(args) -> int:
    from .results import NotARun

    opened = _open_run(args.run)
    if opened is None:
        return 2
    run, state = opened
    s = run.summary or {}
    print(f"run {run.path}: scene {run.scene_name!r}" + (f", run id {s['run_id']}"
                                                          if s.get("run_id") else ""))
    rows = [("status", state.describe())]
    if "wall_seconds" in s:
        rows.append(("wall time", f"{s['wall_seconds']:.1f} s"))
    if "process_seconds" in s:
        rows.append(("process time", ", ".join(f"{p} {v:.1f} s"
                                                for p, v in s["process_seconds"].items())))
    c = s.get("coupling") or {}
    if c.get("step_seconds"):
        rows.append(("coupling share", f"{c['share']:.1%} of the step time (critical process "
                                       f"{c.get('critical_process')})"))
    pv = s.get("provenance") or {}
    if pv:
        git = pv.get("git")
        rows.append(("software", f"pms-fsi {pv.get('package_version')}"
                     + (f" (git {git['commit'][:10]}{', dirty' if git['dirty'] else ''})"
                        if git else "")
                     + f", python {pv.get('python')}, numba {pv.get('numba')}, "
                       f"zenoh {pv.get('zenoh')}; {pv.get('cores_available')} cores"))
    print("\n".join(_table(rows)))
    phases = s.get("phase_seconds") or {}
    if phases:
        print("\nphase timings")
        print("\n".join(_table([(p, round(v["total"] / v["mean"]) if v["mean"] else 0,
                                 f"{v['total']:.3f}", f"{1e3 * v['mean']:.3f}")
                                for p, v in phases.items()],
                               head=("phase", "calls", "total [s]", "mean [ms]"))))
    try:
        mon = run.monitors()
    except (NotARun, OSError) as e:
        print(f"\nmonitors: none readable ({e})")
        return 0
    if mon.names:
        rows = []
        for n in mon.names:
            last = mon.last(n)
            rows.append((n, mon.units.get(n) or "-") + ((last[0], _fmt(last[1]), _fmt(last[2]))
                                                        if last else ("-", "-", "(none)")))
        print(f"\nmonitors (last recorded value, {mon.time.size} rows)")
        print("\n".join(_table(rows, head=("monitor", "unit", "step", "time [s]", "value"))))
    else:
        print("\nmonitors: none ([[output.monitors]] is empty)")
    return 0


def cmd_export(args) -> int:
    from .results import write_frames_npz, write_monitors_csv, write_summary_csv

    if not (args.csv or args.frames):
        print("export: give --csv (monitors.csv, summary.csv) and/or --frames (one NPZ per "
              "frame and solver)", file=sys.stderr)
        return 2
    opened = _open_run(args.run)
    if opened is None:
        return 2
    run, state = opened
    _early_note(state)
    out = args.out or os.path.join(run.path, "export")
    os.makedirs(out, exist_ok=True)
    if args.csv:
        p = os.path.join(out, "monitors.csv")
        mon = run.monitors()
        write_monitors_csv(mon, p)
        print(f"{p}: {mon.time.size} rows of {len(mon.names)} monitors")
        if run.summary is not None:
            p = os.path.join(out, "summary.csv")
            write_summary_csv(run.summary, p)
            print(f"{p}: summary.json as key,value rows")
        else:
            print("no summary.json (the run has not ended): summary.csv not written")
    if args.frames:
        paths = write_frames_npz(run, os.path.join(out, "frames"))
        print(f"{os.path.join(out, 'frames')}: {len(paths)} NPZ files (<solver>_<frame>.npz: "
              f"the frame's arrays as in results.h5, plus time and step)")
    return 0


def _draw(run, names, out, *, reference: bool) -> list[str]:
    from .plotting import plot_monitors, reference_figure

    mon = run.monitors()
    paths = plot_monitors(mon, names or mon.names, out, title=run.scene_name)
    if reference:
        path, what = reference_figure(run, out)
        if path:
            paths.append(path)
        elif "not one of" not in what:
            print(what, file=sys.stderr)
    return paths


def cmd_plot(args) -> int:
    from .plotting import PlotError

    opened = _open_run(args.run)
    if opened is None:
        return 2
    run, state = opened
    out = args.out or os.path.join(run.path, "plots")
    try:
        mon = run.monitors()
    except OSError as e:
        print(f"error: {run.path}: the monitors cannot be read yet ({e})", file=sys.stderr)
        return 1 if args.follow else 2
    unknown = [n for n in args.monitors if n not in mon.names]
    if unknown:
        near = difflib.get_close_matches(unknown[0], mon.names, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        print(f"error: no monitor {unknown[0]!r} in {run.path}{hint} (its monitors: "
              f"{', '.join(mon.names) or 'none'})", file=sys.stderr)
        return 2
    if not mon.names:
        print(f"error: {run.path} records no monitors ([[output.monitors]] is empty)",
              file=sys.stderr)
        return 2
    try:
        if not args.follow:
            _early_note(state)
            for p in _draw(run, args.monitors, out, reference=True):
                print(p)
            return 0
        return _follow(run, args, out)
    except PlotError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


def _follow(run, args, out) -> int:
    """Re-draw every ``args.interval`` s until the run's summary.json says it ended."""
    print(f"following {run.path} (every {args.interval:g} s, Ctrl-C to stop); plots in {out}")
    try:
        while True:
            run.refresh()
            state = run.state()
            try:
                _draw(run, args.monitors, out, reference=state.ended)
            except OSError as e:        # results.h5 caught between two writes: next round
                print(f"  not readable this round: {e}", file=sys.stderr)
            if state.ended:
                print(f"run ended: {state.describe()}")
                return 0
            reached = "no monitor row yet" if state.steps is None else \
                f"step {state.steps}" + (f"/{state.steps_planned}" if state.steps_planned else "")
            print(f"  {time.strftime('%H:%M:%S')} {reached}", flush=True)
            time.sleep(args.interval)
    except KeyboardInterrupt:
        print("stopped following")
        return 130


# -- command line ---------------------------------------------------------------------------
def _scene_args(p: argparse.ArgumentParser, optional: bool = False):
    p.add_argument("scene", nargs="?" if optional else None,
                   help="scene file (TOML), e.g. configs/quickstart.toml"
                   + ("; with --restart, default: the run's own" if optional else ""))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key, validated like the file: --set fluid.dx=0.01, "
                        "--set 'scene.gravity=[0,-9.81]', --set fluid.blocks.0.upper=[1,0.5] "
                        "(TOML values; a bare word is a string); repeatable")
    p.add_argument("--end-time", type=float, default=None, help="override [scene] end_time [s]")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pms-fsi", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser("run", help="run a scene (validates it, starts the processes)")
    _scene_args(p, optional=True)
    p.add_argument("--out", default=None, help="output folder (default runs/<scene name>)")
    p.add_argument("--restart", default=None, metavar="RUN_DIR",
                   help="continue the run in RUN_DIR from its latest checkpoint, into the same "
                        "output ([output] checkpoint_interval); --end-time may be later")
    p.add_argument("--quiet", action="store_true", help="only errors and the final summary "
                   "(run.log still gets every line)")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("check", help="every validation run does, no process started; "
                                     "exit 0 (valid) or 2")
    _scene_args(p)
    p.set_defaults(func=cmd_check)
    p = sub.add_parser("describe", help="the scene keys: one line each, or one key in full")
    p.add_argument("what", nargs="?", metavar="SECTION|KEY",
                   help="a section (fluid, fluid.shifting, structure.members) or a key "
                        "(fluid.dx, fluid.blocks.upper)")
    p.set_defaults(func=cmd_describe)
    p = sub.add_parser("plot", help="PNG plots of a run's monitors (needs matplotlib)")
    p.add_argument("run", help="run folder")
    p.add_argument("monitors", nargs="*", metavar="MONITOR", help="monitors (default all)")
    p.add_argument("--out", default=None, help="folder for the PNGs (default RUN/plots)")
    p.add_argument("--follow", action="store_true",
                   help="re-draw as the run writes, until it ends")
    p.add_argument("--interval", type=float, default=FOLLOW_INTERVAL,
                   help=f"--follow: seconds between re-draws (default {FOLLOW_INTERVAL:g})")
    p.set_defaults(func=cmd_plot)
    p = sub.add_parser("export", help="a run's monitors and summary as CSV, frames as NPZ")
    p.add_argument("run", help="run folder")
    p.add_argument("--csv", action="store_true", help="monitors.csv and summary.csv")
    p.add_argument("--frames", action="store_true",
                   help="frames/<solver>_<NNNNNN>.npz: each frame's particle / beam arrays")
    p.add_argument("--out", default=None, help="output folder (default RUN/export)")
    p.set_defaults(func=cmd_export)
    p = sub.add_parser("info", help="a run's status, timings and last monitor values")
    p.add_argument("run", help="run folder")
    p.set_defaults(func=cmd_info)
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
