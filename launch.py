#!/usr/bin/env python3
"""Run a scene: ``python launch.py configs/<scene>.toml [--out DIR] [--end-time T] [--quiet]``.

Validates the scene, then spawns the coordinator and the solver processes the scene
declares ([fluid] -> fluid process, [structure] -> structure process), prefixes their logs,
shows a progress bar and exits 0 only if every process succeeded.  Results: DIR/results.h5,
DIR/results_*.xdmf, DIR/summary.json, DIR/config.resolved.toml.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import uuid

from coupling.config import describe_all, load_scene
from coupling.schema import ConfigError
from coupling.supervisor import Supervisor, free_ports, interrupt_on


def main(argv=None) -> int:
    # Ctrl-C stops the run even when launch.py was started from a background job of a
    # non-interactive shell, which starts it with SIGINT ignored (Python then keeps SIG_IGN);
    # SIGTERM stops it the same way (exit 143; it used to kill launch.py alone, and the
    # coordinator then failed writing to the closed pipe)
    interrupt_on(signal.SIGINT)
    interrupt_on(signal.SIGTERM)
    ap = argparse.ArgumentParser(prog="launch.py", description=__doc__.split("\n\n")[1])
    ap.add_argument("scene", nargs="?", help="scene file (TOML), e.g. configs/quickstart.toml")
    ap.add_argument("--out", default=None, help="output folder (default runs/<scene name>)")
    ap.add_argument("--end-time", type=float, default=None, help="override [scene] end_time [s]")
    ap.add_argument("--quiet", action="store_true", help="only errors and the final summary")
    ap.add_argument("--describe", action="store_true",
                    help="print every scene key with its default, range and meaning")
    args = ap.parse_args(argv)
    if args.describe:
        print(describe_all())
        return 0
    if not args.scene:
        ap.error("a scene file is required")
    try:
        scene = load_scene(args.scene, end_time=args.end_time)
    except ConfigError as e:
        print(f"config error: {e}", file=sys.stderr)
        return 2
    for text in scene.warnings():
        print(f"warning: {text}", file=sys.stderr)
    out = args.out or os.path.join("runs", scene.scene.name)
    os.makedirs(out, exist_ok=True)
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
    common = [os.path.abspath(args.scene), "--run-id", run_id] + endpoint_args
    if args.end_time is not None:
        common += ["--end-time", repr(args.end_time)]
    py = sys.executable
    sup = Supervisor(quiet=args.quiet)
    if not args.quiet:
        print(f"scene {scene.scene.name!r}: {', '.join(scene.participants)}; "
              f"{scene.n_steps} steps of {scene.scene.dt:g} s; output in {out}", flush=True)
    here = os.path.dirname(os.path.abspath(__file__))
    env = {"PYTHONPATH": here + os.pathsep + os.environ.get("PYTHONPATH", "")}
    sup.start("coordinator", [py, "-m", "coupling.coordinator"] + common + ["--out", out], env)
    for name in scene.participants:
        sup.start(name, [py, "-m", f"{name}_solver"] + common, env)
    code = sup.wait()
    summary_path = os.path.join(out, "summary.json")
    if os.path.exists(summary_path):
        with open(summary_path) as fh:
            s = json.load(fh)
        line = (f"{s.get('status')}: {s.get('steps')} steps, t = {s.get('simulated_time', 0):.4g} s, "
                f"wall {s.get('wall_seconds', 0):.1f} s -> {out}")
        print(line, flush=True)
        if s.get("status") != "ok" and code == 0:
            code = 1
    if code != 0:
        reason = sup.failure or "see the log above"
        print(f"run failed: {reason}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
