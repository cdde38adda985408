"""A Zenoh router for runs across hosts, for sites without ``zenohd``.

    python -m coupling.router tcp/0.0.0.0:7447

opens one session in router mode (multicast scouting off) listening on the given endpoints
and keeps it open until SIGINT / SIGTERM.  The three processes then run in client mode with
``[transport] mode = "client"`` and ``router = "tcp/HOST:7447"`` (README, "Running the
processes on different hosts"); the router only forwards, it holds no state of the run.
"""
from __future__ import annotations

import argparse
import json
import signal
import threading

import zenoh


def router_config(endpoints: list[str]) -> zenoh.Config:
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps("router"))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(list(endpoints)))
    return cfg


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m coupling.router", description=__doc__.split(
        "\n")[0])
    ap.add_argument("listen", nargs="+", help="endpoints to listen on, e.g. tcp/0.0.0.0:7447")
    args = ap.parse_args(argv)
    for ep in args.listen:
        if "/" not in ep:
            ap.error(f"{ep!r} is not a zenoh endpoint like 'tcp/0.0.0.0:7447'")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    session = zenoh.open(router_config(args.listen))
    try:
        print(f"zenoh router listening on {', '.join(args.listen)}", flush=True)
        stop.wait()
    finally:
        session.close()          # always: an open session at exit can hang the interpreter
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
