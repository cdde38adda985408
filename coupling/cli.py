"""Command lines of the three processes (coordinator, fluid, structure).

Each process can be started on its own host::

    python -m coupling.coordinator scene.toml --out runs/x
    python -m fluid_solver scene.toml
    python -m structure_solver scene.toml

with ``[transport]`` naming the endpoints (or ``--endpoint NAME=tcp/HOST:PORT``) and the
same ``--run-id`` (default ``[transport] run_id``, else the scene name) on every host.
"""
from __future__ import annotations

import argparse
import sys

from .config import load_scene
from .schema import ConfigError
from .transport import Endpoints


def _parser(prog: str, *, coordinator: bool) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog)
    ap.add_argument("scene", help="scene file (TOML)")
    ap.add_argument("--run-id", default=None, help="shared key namespace of this run")
    ap.add_argument("--endpoint", action="append", default=[], metavar="NAME=ENDPOINT",
                    help="listen endpoint of a process (coordinator, fluid, structure)")
    ap.add_argument("--end-time", type=float, default=None, help="override [scene] end_time")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scene key (coupling.overrides), as the launcher did")
    if coordinator:
        ap.add_argument("--out", required=True, help="output folder")
        ap.add_argument("--restart", action="store_true",
                        help="continue the run in --out from its latest checkpoint")
    return ap


def _common(args):
    try:
        scene = load_scene(args.scene, end_time=args.end_time, overrides=args.set)
    except ConfigError as e:
        print(f"config error: {e}", file=sys.stderr)
        sys.exit(2)
    overrides = {}
    for item in args.endpoint:
        name, sep, ep = item.partition("=")
        if not sep:
            print(f"--endpoint {item!r}: expected NAME=ENDPOINT", file=sys.stderr)
            sys.exit(2)
        overrides[name] = ep
    endpoints = Endpoints.from_params(scene.transport, overrides)
    run_id = args.run_id or scene.transport.run_id or scene.scene.name
    return scene, endpoints, run_id


def coordinator_args(argv=None):
    args = _parser("python -m coupling.coordinator", coordinator=True).parse_args(argv)
    scene, endpoints, run_id = _common(args)
    return args, scene, endpoints, run_id


def participant_main(name: str, make_adapter, argv=None) -> int:
    """Entry point of a solver process; ``make_adapter(scene, transport)`` builds its adapter."""
    from .participant import run_participant

    args = _parser(f"python -m {name}_solver", coordinator=False).parse_args(argv)
    scene, endpoints, run_id = _common(args)
    return run_participant(name=name, run_id=run_id, endpoints=endpoints,
                           make_adapter=lambda tr: make_adapter(scene, tr),
                           handshake_timeout=scene.transport.handshake_timeout,
                           idle_timeout=max(scene.transport.step_timeout,
                                            scene.transport.first_steps_timeout) + 30.0)
