#!/usr/bin/env python3
"""Run a scene: ``python launch.py configs/<scene>.toml [--out DIR] [--end-time T] [--quiet]``
(``python launch.py --restart RUN_DIR`` continues a run from its latest checkpoint).

Validates the scene, then spawns the coordinator and the solver processes the scene
declares ([fluid] -> fluid process, [structure] -> structure process), prefixes their logs,
shows a progress bar and exits 0 only if every process succeeded.  Results: DIR/results.h5,
DIR/results_*.vtkhdf (and .xdmf), DIR/summary.json, DIR/config.resolved.toml, DIR/run.log.  The same as
``pms-fsi run`` (coupling/command.py), which also has check, describe, plot, export and info.
"""
from __future__ import annotations

import argparse
import sys

from coupling.command import launch
from coupling.config import describe_all


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="launch.py", description=__doc__.split("\n\n")[1])
    ap.add_argument("scene", nargs="?", help="scene file (TOML), e.g. configs/quickstart.toml")
    ap.add_argument("--out", default=None, help="output folder (default runs/<scene name>)")
    ap.add_argument("--end-time", type=float, default=None, help="override [scene] end_time [s]")
    ap.add_argument("--quiet", action="store_true", help="only errors and the final summary")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scene key, as pms-fsi run --set")
    ap.add_argument("--restart", default=None, metavar="RUN_DIR",
                    help="continue the run in RUN_DIR from its latest checkpoint (same output)")
    ap.add_argument("--describe", action="store_true",
                    help="print every scene key with its default, range and meaning")
    args = ap.parse_args(argv)
    if args.describe:
        print(describe_all())
        return 0
    if not args.scene and not args.restart:
        ap.error("a scene file is required (or --restart RUN_DIR)")
    return launch(args.scene, out=args.out, end_time=args.end_time, quiet=args.quiet,
                  overrides=args.set, restart=args.restart)


if __name__ == "__main__":
    sys.exit(main())
