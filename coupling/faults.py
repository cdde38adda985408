"""Fault injection for the reliability tests (a test hook, off by default).

    PMSFSI_FAULT="PROCESS:PHASE:STEP:KIND"      e.g.  PMSFSI_FAULT="fluid:fluid_1_5:9:stop"

PROCESS is ``coordinator``, ``fluid`` or ``structure``; KIND is ``kill`` (SIGKILL to itself),
``stop`` (SIGSTOP to itself: a hang; the launcher's SIGKILL ends it) or ``raise``
(``FaultInjected``, a RuntimeError, raised where the phase runs).  The variable is read once,
as the process starts (``from_env``); a process whose name is not PROCESS ignores it.

Where the fault fires, at coupling step STEP:

- a solver process (``participant.py``): as it starts the phase request PHASE (``fluid_1_5``,
  ``fluid_apply_1_5``, ``fluid_apply``, ``structure_6``, ``fluid_1_4``) or the handshake
  request ``hello`` / ``setup`` (step 0) / ``restore``; for ``output`` and ``checkpoint``
  in the middle of the phase: its fields or state are computed, the reply is not sent;
- the coordinator: as it sends the request of PHASE (a PMS phase, ``hello``, ``setup``); at
  ``step`` as step STEP starts (before any of its requests); for ``output`` in the middle of
  the frame writes (the first process's frame is in ``results.h5``, the next not); for
  ``checkpoint`` in the middle of the checkpoint write (the state files are in the
  temporary folder, which is not yet renamed into place).

Before it acts the process prints ``fault injected (PMSFSI_FAULT): ...`` with the wall
time (``time.time()``), from which ``benchmarks/faults.py`` measures how long the run took
to stop.
"""
from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass

#: the environment variable of the hook
ENV = "PMSFSI_FAULT"
PROCESSES = ("coordinator", "fluid", "structure")
KINDS = ("kill", "stop", "raise")


class FaultInjected(RuntimeError):
    """The error a ``raise`` fault raises."""


@dataclass(frozen=True)
class Fault:
    process: str
    phase: str
    step: int
    kind: str

    def spec(self) -> str:
        return f"{self.process}:{self.phase}:{self.step}:{self.kind}"

    def at(self, phase: str, step: int):
        """Inject the fault if it is the one of ``phase`` at ``step``."""
        if phase != self.phase or step != self.step:
            return
        what = f"{self.kind} in {self.process} at {phase} of step {step}"
        print(f"fault injected ({ENV}): {what} (wall {time.time():.3f})", flush=True)
        if self.kind == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        elif self.kind == "stop":
            os.kill(os.getpid(), signal.SIGSTOP)
        else:
            raise FaultInjected(f"injected fault ({ENV}={self.spec()})")


def parse(text: str) -> Fault:
    """The fault of a ``PMSFSI_FAULT`` value; ValueError naming what is wrong."""
    parts = text.split(":")
    if len(parts) != 4:
        raise ValueError(f"{ENV}={text!r}: expected PROCESS:PHASE:STEP:KIND")
    process, phase, step, kind = parts
    if process not in PROCESSES:
        raise ValueError(f"{ENV}={text!r}: process must be one of {PROCESSES}")
    if kind not in KINDS:
        raise ValueError(f"{ENV}={text!r}: kind must be one of {KINDS}")
    try:
        n = int(step)
    except ValueError:
        raise ValueError(f"{ENV}={text!r}: step must be an integer >= 0") from None
    if n < 0 or not phase:
        raise ValueError(f"{ENV}={text!r}: step must be >= 0 and the phase not empty")
    return Fault(process=process, phase=phase, step=n, kind=kind)


class _NoFault:
    """The hook when ``PMSFSI_FAULT`` is not set or names another process: does nothing."""
    def at(self, phase: str, step: int):
        pass


def from_env(process: str) -> Fault | _NoFault:
    """This process's fault of ``PMSFSI_FAULT`` (read once, at start)."""
    text = os.environ.get(ENV)
    if not text:
        return _NoFault()
    fault = parse(text)
    return fault if fault.process == process else _NoFault()
