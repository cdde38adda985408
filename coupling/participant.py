"""The one loop every solver process runs: receive a request, act, acknowledge.

A solver is wrapped in an *adapter* (``coupling.adapters``) with four methods:

    meta() -> dict              static description for the handshake (counts, dimension, ...)
    setup(body) -> dict         the partner's static metadata arrives; finish building
    phase(name, step, t, monitors) -> dict    run one PMS phase, return the ack body
                                (phase ``checkpoint``: ``{"state": state()}``)
    load_state(state)           a restart: continue from a checkpoint's state (after setup)
    close()                     release resources

The loop knows nothing of the physics; the adapter knows nothing of the coordinator.
"""
from __future__ import annotations

import os
import queue
import signal
import sys
import time
import traceback
from dataclasses import dataclass

from . import faults
from .protocol import Message, ProtocolError, decode
from .transport import Endpoints, PartnerTimeout, PeerLost, Superseded, Transport

#: exit code of a process that stops because another one failed or disappeared (a participant
#: whose coordinator is gone, the coordinator whose participant failed): the supervisor blames
#: the other process
PARTNER_FAILED = 3
#: the exit code of the SIGTERM ``install_sigterm`` turned into SystemExit, once one came: raised
#: inside a numba function, that SystemExit surfaces as a SystemError instead
terminated: int | None = None


def install_sigterm():
    """Turn SIGTERM into SystemExit so ``finally`` blocks close sessions and files."""
    def _handler(signum, frame):
        global terminated
        terminated = 128 + signum
        raise SystemExit(terminated)
    signal.signal(signal.SIGTERM, _handler)


@dataclass
class LastRequest:
    """The last request this process had, as its messages say it: "'phase' fluid_1_5 of step
    9, answered"; it tells how far a coordinator that disappeared got."""
    text: str | None = None


def log(name: str, text: str):
    print(text, flush=True)


def run_participant(*, name: str, run_id: str, endpoints: Endpoints, make_adapter,
                    handshake_timeout: float, idle_timeout: float) -> int:
    """Serve control requests until ``stop``; returns the process exit code."""
    install_sigterm()
    fault = faults.from_env(name)   # the test hook (coupling/faults.py), off by default
    adapter = None
    with Transport(name=name, run_id=run_id, endpoints=endpoints) as tr:
        ctrl = tr.queryable(tr.keys.ctrl(name))
        adapter = make_adapter(tr)
        tr.announce()
        log(name, f"ready (pid {os.getpid()})")
        last = LastRequest()
        try:
            return _serve(name, tr, ctrl, adapter, handshake_timeout, idle_timeout, fault, last)
        except SystemExit:
            if terminated is not None and last.text:
                log(name, f"stopped by the launcher (the last request was {last.text})")
            raise
        finally:
            adapter.close()


def _gone(name, last_request: str | None) -> int:
    """The coordinator is gone: say so with the last request this process had (which tells
    how far the coordinator got), and stop."""
    log(name, "ERROR: the coordinator disappeared; stopping"
        + (f" (the last request was {last_request})" if last_request else ""))
    return PARTNER_FAILED


def _serve(name, tr, ctrl, adapter, handshake_timeout, idle_timeout, fault,
           req: LastRequest) -> int:
    seen_coordinator = False
    last = time.monotonic()
    while True:
        try:
            query = ctrl.get(timeout=0.05)
        except queue.Empty:
            if tr.alive("coordinator"):
                seen_coordinator = True
            try:
                tr.raise_if_lost(("coordinator",))
            except PeerLost:
                return _gone(name, req.text)
            waited = time.monotonic() - last
            limit = idle_timeout if seen_coordinator else handshake_timeout
            if waited > limit:
                log(name, f"ERROR: no request from the coordinator for {waited:.0f} s; stopping")
                return 4
            continue
        last = time.monotonic()
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            msg = decode(payload, run_id=tr.run_id, expect=("hello", "setup", "restore", "phase", "stop"),
                         where=tr.keys.ctrl(name))
        except ProtocolError as e:
            tr.reply_error(query, str(e))
            log(name, f"ERROR: {e}")
            return 5
        what = msg.body.get("phase", msg.type) if msg.type == "phase" else msg.type
        req.text = f"{msg.type!r}" + (f" {what}" if msg.type == "phase" else "") + \
            f" of step {msg.step}, not answered"
        try:
            # a fault of the hook fires as the phase starts; in the output and checkpoint
            # phases once the fields or the state are computed, before the reply
            if what not in ("output", "checkpoint"):
                fault.at(what, msg.step)
            if msg.type == "hello":
                reply = Message(type="meta", src=name, step=msg.step, t=msg.t, body=adapter.meta())
            elif msg.type == "setup":
                reply = Message(type="ack", src=name, step=msg.step, t=msg.t,
                                body=adapter.setup(msg.body))
            elif msg.type == "restore":
                adapter.load_state(msg.body["state"])
                reply = Message(type="ack", src=name, step=msg.step, t=msg.t, body={})
            elif msg.type == "phase":
                t0 = time.perf_counter()
                body = adapter.phase(msg.body["phase"], msg.step, msg.t,
                                     msg.body.get("monitors", []))
                if what in ("output", "checkpoint"):
                    fault.at(what, msg.step)
                t1 = time.perf_counter()
                # perf_counter is CLOCK_MONOTONIC, shared by the processes of one host: the
                # coordinator splits the round trip into request and reply latency with it
                body.update(wall=t1 - t0, t_start=t0, t_end=t1)
                body["report"] = {**body.get("report", {}), "messages": dict(tr.counts)}
                reply = Message(type="ack", src=name, step=msg.step, t=msg.t, body=body)
            else:  # stop
                tr.reply(query, Message(type="ack", src=name, step=msg.step, t=msg.t, body={}))
                status = msg.body.get("status", "ok")
                if status != "ok":  # another process failed; this one did nothing wrong
                    log(name, f"stopping: {msg.body.get('reason', status)}")
                return 0
        except (Superseded, PeerLost, PartnerTimeout) as e:
            # waiting for a partner's data when the coordinator moved on (to stop the run), the
            # partner died or its data did not come in time (it hangs): this process did
            # nothing wrong; the coordinator, which sees the partner's failure, sends the stop
            # (unless it is the one that is gone)
            tr.reply_error(query, f"{type(e).__name__}: {e}")
            if not tr.alive("coordinator"):
                return _gone(name, req.text)
            log(name, f"phase {msg.body.get('phase', msg.type)} of step {msg.step} given up: {e}")
            continue
        except Exception as e:
            if terminated is not None:  # stopped by the launcher, not a failure of the phase
                raise SystemExit(terminated) from None
            reason = f"{type(e).__name__}: {e}"
            tr.reply_error(query, reason)
            log(name, f"ERROR in {req.text.removesuffix(', not answered')}: {reason}")
            if not isinstance(e, (ValueError, RuntimeError, ArithmeticError)):
                traceback.print_exc(file=sys.stdout)  # an unexpected error: show where
                sys.stdout.flush()
            return 1
        tr.reply(query, reply)
        req.text = req.text.replace("not answered", "answered")
