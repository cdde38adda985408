"""Coupling protocol: key expressions and message schemas, in one place.

Every message is a msgpack map (the *envelope*)::

    {"v": PROTOCOL_VERSION, "run": run_id, "type": <type>, "src": <sender>,
     "step": <step index>, "t": <simulation time [s]>, "body": {...}}

numpy arrays inside ``body`` travel as msgpack extension type 42 whose payload is the msgpack
array ``[dtype.str, shape, raw bytes]`` (C order, no pickle).

Key expressions (``<run>`` is the run id; one run never hears another):

=============================  ============  ===========================================
key                            kind          traffic
=============================  ============  ===========================================
``pmsfsi/<run>/ctrl/<name>``   queryable     coordinator -> participant: one phase per query;
                                             the reply is the phase acknowledgement
``pmsfsi/<run>/alive/<name>``  liveliness    every process (coordinator included)
``pmsfsi/<run>/data/loads``    pub/sub       fluid -> structure: element nodal loads
``pmsfsi/<run>/data/motion``   pub/sub       structure -> fluid: particle kinematics
=============================  ============  ===========================================

Message types (``type``) and bodies:

``hello``       (query, coordinator -> participant) body ``{}``; reply ``meta``:
                ``{"dimension", "n_particles", "n_elements", "n_nodes", "dt", ...}``;
                the structure's meta also holds the member particles (static, sent once):
                ``particles: {x0, volume0, element, member, xi}``, ``elements``, ``nodes``.
``setup``       (query -> participant) body: the partner's static metadata (the fluid gets
                the member particles); reply ``ack`` with the participant's final counts.
``restore``     (query -> participant, a restart, after ``setup``) body ``{"state": ...}``:
                the participant's part of a checkpoint (coupling/checkpoint.py); reply ``ack``.
``phase``       (query -> participant) body ``{"phase": name, "monitors": [names due]}``;
                phases ``fluid_1_5``, ``fluid_apply_1_5``, ``structure_6``, ``fluid_apply``
                (coupled; coupling/coordinator.py), ``fluid_1_4`` (fluid only), ``output``,
                ``checkpoint`` (the reply carries ``state``: the participant's checkpoint);
                reply ``ack``: ``{"wall": seconds, "monitors": {name: value}, "report": {...},
                "timing": {part: seconds}}``; the ``output`` reply carries
                ``fields: {name: array}``; a ``structure_6`` reply may carry ``events``: a
                list of ``{"kind": "fracture" | "hinge", "time", "step", "element",
                "member", "end": "" | "A" | "B"}`` that happened in the step.
``stop``        (query -> participant) body ``{"status": "ok" | "error", "reason"}``.
``loads``       (pub, fluid -> structure) body ``{"element_loads": (n_elem, 2, 6)}``:
                forces and torques on both nodes of every element (eqs 31-34).
``motion``      (pub, structure -> fluid) body ``{"du": (n_p, dim), "velocity": (n_p, dim),
                "element_strain": (n_elem,), "nodes": (n_nodes, 3)}``; optional
                ``"lumping_map": {"element": (n_p,) int, "xi": (n_p,)}`` in a step where the
                set of fractured elements changed: the fluid lumps the particle forces with
                it from then on (eqs 31-34; ``structure_solver.broken_elements``).  A broken
                element's ``element_strain`` is 0.
``error``       (query reply error) body ``{"reason": str}``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import msgpack
import numpy as np

PROTOCOL_VERSION = 1
_ND_EXT = 42
PREFIX = "pmsfsi"


class ProtocolError(RuntimeError):
    """A message that is truncated, foreign (other protocol or run) or of the wrong type."""


@dataclass(frozen=True)
class Keys:
    run_id: str

    def ctrl(self, name: str) -> str:
        return f"{PREFIX}/{self.run_id}/ctrl/{name}"

    def alive(self, name: str) -> str:
        return f"{PREFIX}/{self.run_id}/alive/{name}"

    @property
    def alive_all(self) -> str:
        return f"{PREFIX}/{self.run_id}/alive/*"

    @property
    def loads(self) -> str:
        return f"{PREFIX}/{self.run_id}/data/loads"

    @property
    def motion(self) -> str:
        return f"{PREFIX}/{self.run_id}/data/motion"


@dataclass(frozen=True)
class Message:
    type: str
    src: str
    step: int
    t: float
    body: dict = field(default_factory=dict)


def _default(obj):
    if isinstance(obj, np.ndarray):
        arr = np.ascontiguousarray(obj)
        if arr.dtype.hasobject:
            raise TypeError("object arrays cannot be sent")
        return msgpack.ExtType(_ND_EXT, msgpack.packb(
            [arr.dtype.str, list(arr.shape), arr.tobytes()], use_bin_type=True))
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _ext_hook(code, data):
    if code != _ND_EXT:
        raise ProtocolError(f"unknown msgpack extension type {code}")
    dtype, shape, raw = msgpack.unpackb(data, raw=False)
    arr = np.frombuffer(raw, dtype=np.dtype(dtype))
    return arr.reshape(shape)


def encode(msg: Message, *, run_id: str) -> bytes:
    return msgpack.packb({"v": PROTOCOL_VERSION, "run": run_id, "type": msg.type, "src": msg.src,
                          "step": int(msg.step), "t": float(msg.t), "body": msg.body},
                         default=_default, use_bin_type=True)


def decode(data: bytes, *, run_id: str, expect: str | tuple[str, ...] | None = None,
           where: str = "") -> Message:
    """Decode and check an envelope; raise ProtocolError naming what is wrong."""
    where = f" on {where}" if where else ""
    try:
        env = msgpack.unpackb(data, raw=False, ext_hook=_ext_hook, strict_map_key=False)
    except ProtocolError:
        raise
    except Exception as e:  # msgpack raises several types for truncated / garbage input
        raise ProtocolError(f"truncated or malformed message{where} ({len(data)} bytes): "
                            f"{type(e).__name__}: {e}") from None
    if not isinstance(env, dict) or "v" not in env:
        raise ProtocolError(f"foreign message{where}: not a {PREFIX} envelope")
    if env["v"] != PROTOCOL_VERSION:
        raise ProtocolError(f"foreign message{where}: protocol version {env['v']!r}, "
                            f"expected {PROTOCOL_VERSION}")
    if env.get("run") != run_id:
        raise ProtocolError(f"foreign message{where}: run id {env.get('run')!r}, "
                            f"expected {run_id!r}")
    missing = [k for k in ("type", "src", "step", "t", "body") if k not in env]
    if missing:
        raise ProtocolError(f"malformed message{where}: missing {missing}")
    if expect is not None:
        allowed = (expect,) if isinstance(expect, str) else expect
        if env["type"] not in allowed:
            raise ProtocolError(f"unexpected message type {env['type']!r}{where}; "
                                f"expected {list(allowed)}")
    return Message(type=env["type"], src=env["src"], step=env["step"], t=env["t"],
                   body=env["body"])
