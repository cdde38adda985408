"""Per-step exchange cost of the coupling transport, against a raw TCP socket.

    python benchmarks/transport.py [--steps 300] [--compute FLUID_MS,STRUCTURE_MS]

One coupled step sends the element loads (n_elem x 2 x 6 float64) fluid -> structure and
the particle kinematics (du and velocity, n_p x 3 each, plus n_elem strains and the nodes)
back.  Both go through the real protocol (msgpack envelope, numpy ext type) over Zenoh
pub/sub (reliable, BLOCK) between two processes; the baseline sends the same bytes over a
raw TCP socket (length-prefixed) in the same run.  Prints one table (median per step).

``--compute F,S`` reproduces the pattern of a coupled step: the fluid stand-in computes for F ms
before it publishes the loads, the structure stand-in for S ms between the loads and its reply,
and the table gives the step time less F + S, i.e. what the exchange adds to a step.  Processes
that were idle for milliseconds answer more slowly than back to back (thread wake-ups in the
transport, cold caches), so this is the number to compare with ``summary.json["coupling"]``:
``--compute 14,1.7`` is the 2D paper-resolution case 1 (benchmarks/validation.py).
"""
from __future__ import annotations

import argparse
import os
import socket
import struct
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from coupling.protocol import Message, decode, encode  # noqa: E402
from coupling.supervisor import free_ports  # noqa: E402
from coupling.transport import Endpoints, Transport  # noqa: E402

CASES = [(1_000, 10), (10_000, 100), (100_000, 1000)]
RUN = "bench"


def busy(ms):
    """Stand-in for a solver's work: numpy arithmetic for ``ms`` milliseconds."""
    if ms <= 0:
        return
    t_end = time.perf_counter() + ms * 1e-3
    x = np.random.rand(20000)
    while time.perf_counter() < t_end:
        x *= 1.0000001


def payloads(n_p, n_e):
    loads = Message(type="loads", src="fluid", step=0, t=0.0,
                    body={"element_loads": np.random.rand(n_e, 2, 6)})
    motion = Message(type="motion", src="structure", step=0, t=0.0,
                     body={"du": np.random.rand(n_p, 3), "velocity": np.random.rand(n_p, 3),
                           "element_strain": np.random.rand(n_e),
                           "nodes": np.random.rand(n_e + 1, 3)})
    return loads, motion


def echo_zenoh(eps, steps, compute):
    """Structure stand-in: receive loads, answer with motion (decode + encode each step)."""
    with Transport(name="structure", run_id=RUN, endpoints=eps) as tr:
        sub = tr.subscriber(tr.keys.loads)
        pub = tr.publisher(tr.keys.motion)
        tr.announce()
        tr.wait_matching(pub, 30)
        for n_p, n_e in CASES:
            _, motion = payloads(n_p, n_e)
            for step in range(steps + 1):
                tr.receive(sub, expect="loads", step=step, timeout=60, where="loads",
                           partner="fluid")
                busy(compute[1])
                tr.publish(pub, Message(type="motion", src="structure", step=step, t=0.0,
                                        body=motion.body))


def run_zenoh(eps, steps, compute):
    out = {}
    with Transport(name="fluid", run_id=RUN, endpoints=eps) as tr:
        pub = tr.publisher(tr.keys.loads)
        sub = tr.subscriber(tr.keys.motion)
        tr.announce()
        tr.wait_alive(["structure"], 30)
        tr.wait_matching(pub, 30)
        for n_p, n_e in CASES:
            loads, _ = payloads(n_p, n_e)
            times = []
            for step in range(steps + 1):
                busy(compute[0])
                t0 = time.perf_counter()
                tr.publish(pub, Message(type="loads", src="fluid", step=step, t=0.0, body=loads.body))
                tr.receive(sub, expect="motion", step=step, timeout=60, where="motion",
                           partner="structure")
                times.append(time.perf_counter() - t0 - compute[1] * 1e-3)
            out[(n_p, n_e)] = float(np.median(times[1:]))
    return out


def _send(sock, data):
    sock.sendall(struct.pack("!Q", len(data)) + data)


def _recv(sock):
    head = b""
    while len(head) < 8:
        head += sock.recv(8 - len(head))
    n = struct.unpack("!Q", head)[0]
    buf = bytearray(n)
    view, got = memoryview(buf), 0
    while got < n:
        got += sock.recv_into(view[got:], n - got)
    return bytes(buf)


def echo_socket(port, steps, compute):
    srv = socket.create_server(("127.0.0.1", port))
    conn, _ = srv.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    for n_p, n_e in CASES:
        _, motion = payloads(n_p, n_e)
        for step in range(steps + 1):
            decode(_recv(conn), run_id=RUN)
            busy(compute[1])
            _send(conn, encode(Message(type="motion", src="s", step=step, t=0.0, body=motion.body),
                               run_id=RUN))
    conn.close()
    srv.close()


def run_socket(port, steps, compute):
    out = {}
    for _ in range(100):
        try:
            sock = socket.create_connection(("127.0.0.1", port))
            break
        except ConnectionRefusedError:
            time.sleep(0.05)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    for n_p, n_e in CASES:
        loads, _ = payloads(n_p, n_e)
        times = []
        for step in range(steps + 1):
            busy(compute[0])
            t0 = time.perf_counter()
            _send(sock, encode(Message(type="loads", src="f", step=step, t=0.0, body=loads.body),
                               run_id=RUN))
            decode(_recv(sock), run_id=RUN)
            times.append(time.perf_counter() - t0 - compute[1] * 1e-3)
        out[(n_p, n_e)] = float(np.median(times[1:]))
    sock.close()
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--compute", default="0,0",
                    help="FLUID_MS,STRUCTURE_MS of work per step around the exchange")
    ap.add_argument("--role", default="main", help=argparse.SUPPRESS)
    ap.add_argument("--ports", default="", help=argparse.SUPPRESS)
    args = ap.parse_args()
    try:
        compute = tuple(float(c) for c in args.compute.split(","))
        if len(compute) != 2 or min(compute) < 0:
            raise ValueError
    except ValueError:
        ap.error(f"--compute: expected two non-negative numbers FLUID_MS,STRUCTURE_MS, "
                 f"got {args.compute!r}")
    if args.role != "main":
        p = [int(x) for x in args.ports.split(",")]
        if args.role == "zenoh":
            echo_zenoh(Endpoints(listen={"fluid": f"tcp/127.0.0.1:{p[0]}",
                                         "structure": f"tcp/127.0.0.1:{p[1]}"}), args.steps, compute)
        else:
            echo_socket(p[2], args.steps, compute)
        return
    ports = free_ports(3)
    pstr = ",".join(map(str, ports))
    me = os.path.abspath(__file__)
    role = [sys.executable, me, "--ports", pstr, "--steps", str(args.steps),
            "--compute", args.compute, "--role"]
    echo = subprocess.Popen(role + ["zenoh"])
    z = run_zenoh(Endpoints(listen={"fluid": f"tcp/127.0.0.1:{ports[0]}",
                                    "structure": f"tcp/127.0.0.1:{ports[1]}"}), args.steps,
                  compute)
    echo.wait()
    echo = subprocess.Popen(role + ["socket"])
    s = run_socket(ports[2], args.steps, compute)
    echo.wait()
    if max(compute) > 0:
        print(f"exchange per step with {compute[0]:g} ms of fluid and {compute[1]:g} ms of "
              f"structure work around it (step time less the work):")
    print(f"{'particles':>10} {'elements':>9} {'bytes/step':>11} {'zenoh ms':>9} "
          f"{'socket ms':>10} {'ratio':>6}")
    for n_p, n_e in CASES:
        loads, motion = payloads(n_p, n_e)
        nbytes = len(encode(loads, run_id=RUN)) + len(encode(motion, run_id=RUN))
        zt, st = z[(n_p, n_e)] * 1e3, s[(n_p, n_e)] * 1e3
        print(f"{n_p:>10} {n_e:>9} {nbytes:>11} {zt:>9.3f} {st:>10.3f} {zt / st:>6.2f}")


if __name__ == "__main__":
    main()
