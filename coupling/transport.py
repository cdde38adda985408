"""Zenoh session for one process: endpoints, reliable pub/sub, queries, liveliness.

Rules learnt on this kind of machine (METHOD.md section 6) and enforced here:
peer mode with multicast scouting off and explicit endpoints; every publisher is reliable
with CongestionControl.BLOCK; no publish before a matching subscriber exists
(``wait_matching``); callbacks only push into ``queue.Queue`` so that the main thread
receives (callbacks need the GIL); the session is closed in ``finally`` (``with``).
"""
from __future__ import annotations

import json
import queue
import time
from dataclasses import dataclass

import zenoh

from .protocol import Keys, Message, ProtocolError, decode, encode

PARTICIPANTS = ("coordinator", "fluid", "structure")
#: Zenoh's default lease (transport/link/tx/lease): a peer silent this long is dropped [s]
LEASE = 10.0


class TransportTimeout(TimeoutError):
    """No answer in time; ``who``: the process that did not answer, if one is to blame."""
    def __init__(self, text: str, who: str | None = None):
        super().__init__(text)
        self.who = who


class PeerLost(RuntimeError):
    """A process whose liveliness token disappeared, or whose session closed before it
    answered a request."""
    def __init__(self, text: str, who: str | None = None):
        super().__init__(text)
        self.who = who


class PartnerTimeout(TransportTimeout):
    """A partner's data message did not come in time (``receive``): the partner is slow or
    hung, not the process that waited; the coordinator, which waits for the partner's reply,
    names it."""


class Superseded(RuntimeError):
    """A new control request arrived while this process waited for a partner's data: the
    coordinator has given up on the phase (it sends a process one request at a time), most
    likely to stop the run after the partner failed."""


@dataclass(frozen=True)
class Endpoints:
    """Where each process listens (peer mode) or the router (client mode)."""
    mode: str = "peer"
    router: str | None = None
    listen: dict | None = None  # name -> endpoint

    @classmethod
    def from_params(cls, tp, overrides: dict | None = None):
        listen = {n: getattr(tp, n) for n in PARTICIPANTS if getattr(tp, n)}
        listen.update(overrides or {})
        return cls(mode=tp.mode, router=tp.router, listen=listen)

    def zenoh_config(self, name: str) -> zenoh.Config:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", json.dumps(self.mode))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        if self.mode == "client":
            cfg.insert_json5("connect/endpoints", json.dumps([self.router]))
            return cfg
        listen = self.listen or {}
        if name not in listen:
            raise ValueError(f"transport.{name}: no listen endpoint for process {name!r}; "
                             f"give one in [transport] or start through launch.py")
        cfg.insert_json5("listen/endpoints", json.dumps([listen[name]]))
        others = [ep for n, ep in listen.items() if n != name]
        cfg.insert_json5("connect/endpoints", json.dumps(others))
        return cfg


class Transport:
    """One process's zenoh session (use as a context manager)."""

    def __init__(self, *, name: str, run_id: str, endpoints: Endpoints):
        self.name = name
        self.run_id = run_id
        self.keys = Keys(run_id)
        self.endpoints = endpoints
        self.session = None
        self._alive = {}
        self._lost: "queue.Queue[str]" = queue.Queue()
        self._entities = []
        self._control = None
        #: data messages this process published and received (checked in step order by
        #: ``receive``), reported in every phase reply: a lost message is a timeout and a
        #: reordered one a ProtocolError, so equal counts on both sides mean none was lost
        self.counts = {"published": 0, "received": 0}

    # -- lifecycle ----------------------------------------------------------------------
    def __enter__(self):
        self.session = zenoh.open(self.endpoints.zenoh_config(self.name))
        self._entities.append(self.session.liveliness().declare_subscriber(
            self.keys.alive_all, self._on_liveliness, history=True))
        return self

    def announce(self):
        """Declare this process's liveliness token: call it once every queryable and
        subscriber is declared, because partners start talking as soon as they see it."""
        self._entities.append(self.session.liveliness().declare_token(self.keys.alive(self.name)))

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self):
        if self.session is None:
            return
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except Exception:  # undeclare after the peer vanished can fail; closing still must happen
                pass
        self._entities.clear()
        try:
            self.session.close()
        except zenoh.ZError as e:  # times out (10 s) while a stopped peer's endpoint is redialled
            print(f"warning: closing the Zenoh session: {e}", flush=True)
        self.session = None

    # -- liveliness ---------------------------------------------------------------------
    def _on_liveliness(self, sample):
        who = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind == zenoh.SampleKind.PUT:
            self._alive[who] = True
        else:
            self._alive[who] = False
            self._lost.put(who)

    def alive(self, name: str) -> bool:
        return self._alive.get(name, False)

    def wait_alive(self, names, timeout: float, *, check=None):
        """Block until every process in ``names`` holds its liveliness token."""
        t_end = time.monotonic() + timeout
        while not all(self.alive(n) for n in names):
            if check is not None:
                check()
            if time.monotonic() > t_end:
                missing = [n for n in names if not self.alive(n)]
                raise TransportTimeout(f"no sign of process(es) {missing} after {timeout:.0f} s "
                                       f"(transport.handshake_timeout)")
            time.sleep(0.005)

    def raise_if_lost(self, names):
        """Raise PeerLost if one of ``names`` dropped its token since the last call."""
        while True:
            try:
                who = self._lost.get_nowait()
            except queue.Empty:
                return
            if who in names:
                raise PeerLost(f"process {who!r} disappeared (its liveliness token was dropped)",
                               who)

    # -- queries (control) --------------------------------------------------------------
    def queryable(self, key: str) -> "queue.Queue":
        q: "queue.Queue" = queue.Queue()
        self._entities.append(self.session.declare_queryable(key, q.put))
        self._control = q  # ``receive`` watches it (see Superseded)
        return q

    def reply(self, query, msg: Message):
        query.reply(query.key_expr, encode(msg, run_id=self.run_id), express=True)
        query.drop()  # finalises the query: the requester's reply stream ends now

    def reply_error(self, query, reason: str):
        query.reply_err(encode(Message(type="error", src=self.name, step=-1, t=0.0,
                                       body={"reason": reason}), run_id=self.run_id))
        query.drop()

    def send(self, target: str, msg: Message, *, timeout: float) -> "Pending":
        """Send ``msg`` to ``target``'s control queryable; ``collect`` waits for the reply.
        Sending returns at once, so requests to two processes can be in flight together."""
        key = self.keys.ctrl(target)
        replies = self.session.get(key, payload=encode(msg, run_id=self.run_id),
                                   timeout=timeout, congestion_control=zenoh.CongestionControl.BLOCK,
                                   express=True)
        return Pending(target=target, key=key, msg=msg, timeout=timeout, replies=replies,
                       t0=time.monotonic())

    def collect(self, pending: "Pending", *, expect=None) -> Message:
        """The one reply to a sent request (RemoteError if it is an error reply)."""
        got, timed_out = None, False
        for r in pending.replies:
            if r.ok is not None:
                got = decode(r.ok.payload.to_bytes(), run_id=self.run_id, expect=expect,
                             where=pending.key)
            else:
                raw = r.err.payload.to_bytes()
                try:
                    err = decode(raw, run_id=self.run_id, where=pending.key)
                except ProtocolError:  # an error from zenoh itself, e.g. b"Timeout"
                    if raw.strip().lower() != b"timeout":
                        raise RemoteError(pending.target, raw.decode(errors="replace"),
                                          _what(pending.msg)) from None
                    timed_out = True
                    break
                raise RemoteError(pending.target, err.body.get("reason", "?"), _what(pending.msg))
        if got is None:
            raise self._no_reply(pending, timed_out)
        return got

    @staticmethod
    def _no_reply(pending: "Pending", timed_out: bool) -> Exception:
        """Why a request got no reply.  Its reply stream ends early, without a reply, when the
        target's session closes: at once when the process dies (its sockets close), after the
        Zenoh lease when it stops running (SIGSTOP).  Its liveliness token goes at about the
        same moment, so ``alive`` cannot tell (it said "alive" for a process killed by
        SIGKILL).  ``waited`` is counted to now, when the reply is collected: an upper bound."""
        who, msg = pending.target, pending.msg
        what = _what(msg)
        waited = time.monotonic() - pending.t0
        if timed_out or waited >= pending.timeout:
            limit = ("" if msg.type == "stop" else
                     "transport.handshake_timeout; " if msg.type in ("hello", "setup") else
                     "transport.first_steps_timeout; " if msg.step <= 2 else
                     "transport.step_timeout; ")
            return TransportTimeout(f"process {who!r} did not answer {what} within the "
                                    f"{pending.timeout:.0f} s limit ({limit}waited "
                                    f"{waited:.1f} s)", who)
        if waited >= 0.8 * LEASE:
            return PeerLost(f"process {who!r} did not answer {what} for {waited:.1f} s: its "
                            f"Zenoh session closed without a reply (the process exited, or was "
                            f"silent for the Zenoh lease, {LEASE:.0f} s; the reply's limit is "
                            f"{pending.timeout:.0f} s)", who)
        return PeerLost(f"process {who!r} disappeared during {what}: its Zenoh session closed "
                        f"within {waited:.2f} s of the request, without a reply", who)

    def request(self, target: str, msg: Message, *, timeout: float, expect=None) -> Message:
        """Send ``msg`` to ``target``'s control queryable and return its one reply."""
        return self.collect(self.send(target, msg, timeout=timeout), expect=expect)

    # -- pub/sub (solver data) ----------------------------------------------------------
    def publisher(self, key: str):
        pub = self.session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE, express=True)
        self._entities.append(pub)
        return pub

    def wait_matching(self, pub, timeout: float):
        t_end = time.monotonic() + timeout
        while not pub.matching_status.matching:
            if time.monotonic() > t_end:
                raise TransportTimeout(f"no subscriber for {pub.key_expr} after {timeout:.0f} s")
            time.sleep(0.002)

    def publish(self, pub, msg: Message):
        pub.put(encode(msg, run_id=self.run_id))
        self.counts["published"] += 1

    def subscriber(self, key: str) -> "queue.Queue":
        q: "queue.Queue" = queue.Queue()
        self._entities.append(self.session.declare_subscriber(
            key, lambda s: q.put(s.payload.to_bytes())))
        return q

    def receive(self, q: "queue.Queue", *, expect: str, step: int, timeout: float,
                where: str, partner: str) -> Message:
        """Next message on a subscriber queue; it must be of ``expect`` type for ``step``."""
        t_end = time.monotonic() + timeout
        while True:
            try:
                data = q.get(timeout=0.05)
                break
            except queue.Empty:
                self.raise_if_lost((partner, "coordinator"))
                if self._control is not None and not self._control.empty():
                    raise Superseded(f"stopped waiting for the {expect!r} message of step {step} "
                                     f"from {partner}: the coordinator sent a new request")
                if time.monotonic() > t_end:
                    raise PartnerTimeout(f"no {expect!r} message from {partner} for step {step} "
                                         f"within {timeout:.0f} s", partner) from None
        msg = decode(data, run_id=self.run_id, expect=expect, where=where)
        if msg.step != step:
            raise ProtocolError(f"{expect!r} message on {where} is for step {msg.step}, "
                                f"expected step {step} (a message was lost or duplicated)")
        self.counts["received"] += 1
        return msg


def _what(msg: Message) -> str:
    """A request as the messages name it: "'phase' fluid_1_5 of step 9"."""
    return f"{msg.type!r} {msg.body.get('phase', '')}".rstrip() + f" of step {msg.step}"


@dataclass
class Pending:
    """A control request in flight (``Transport.send``)."""
    target: str
    key: str
    msg: Message
    timeout: float
    replies: object
    t0: float          # when it was sent (monotonic)


class RemoteError(RuntimeError):
    """An error reply: ``who`` failed ``what`` (the request) for ``reason``."""
    def __init__(self, who: str, reason: str, what: str | None = None):
        super().__init__(f"process {who!r} failed: {reason}" + (f" (in {what})" if what else ""))
        self.who = who
        self.reason = reason
