"""Process supervision for ``launch.py``: spawn, prefix logs, progress bar, stop on failure.

The supervisor never opens Zenoh (processes are started with ``subprocess``, never forked
from a process holding a session).  When one process exits non-zero, the others get
SIGTERM (then SIGKILL after a grace period) and the run ends with a message naming the
process, its exit code and its last log lines.

The process named is the one that failed first, by the time its exit was seen, except that an
exit with ``PARTNER_FAILED`` (a participant whose coordinator disappeared, the coordinator
whose participant failed) is a consequence: a process that failed for a reason of its own is
named instead.  The others' exits are mentioned in one line.  A process that does not answer
(hung, or stopped by SIGSTOP) fails no exit of its own: the coordinator, which stops the run
for it, names it in a ``BLAME <name> <what happened>`` line, and with only consequences seen,
the process named there is blamed as hung if it is still running.  A coordinator that does
not answer is seen by the participants, which lose its Zenoh session and exit with
``PARTNER_FAILED``: with only those exits seen and the coordinator still running after
``CAUSE_WAIT``, it is named as hung.

``context`` adds where the named process was, as the others saw it: the coordinator's
``BLAME`` text for a participant that exited on its own (killed, or its error: which request),
the participants' last requests for the coordinator.

SIGTERM (``interrupt_on``) stops the run like Ctrl-C: every process is stopped and ``wait``
returns 128 + the signal's number (130 for SIGINT, 143 for SIGTERM).

With ``log`` (a path: the run folder's ``run.log``) every line goes to that file too, flushed
per line, as the terminal shows it but complete: also the lines ``quiet`` leaves off, and of
the progress bar only its last state (not the carriage-return updates).
"""
from __future__ import annotations

import collections
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

from .participant import PARTNER_FAILED


#: the progress bar's rate (and ETA) is measured over this much of the latest wall time [s]
RATE_WINDOW = 10.0
#: with no step done this long after the start, say why the first step can take minutes [s]
COMPILE_HINT_AFTER = 30.0
#: with only consequences (PARTNER_FAILED) seen, wait this long for the failure they follow [s]
CAUSE_WAIT = 2.0


def interrupt_on(signum: int):
    """Make ``signum`` stop the run as Ctrl-C does (KeyboardInterrupt, with the signal)."""
    def _handler(sig, frame):
        raise KeyboardInterrupt(sig)
    signal.signal(signum, _handler)


def free_ports(n: int) -> list[int]:
    """n distinct free TCP ports on loopback (bound then released)."""
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


@dataclass
class Proc:
    name: str
    argv: list[str]
    popen: subprocess.Popen | None = None
    tail: collections.deque = field(default_factory=lambda: collections.deque(maxlen=15))
    reader: threading.Thread | None = None
    exited: float | None = None   # when the supervisor first saw it exited (monotonic)
    stopped: bool = False         # the supervisor sent it SIGTERM
    error: str | None = None      # its last line with "ERROR" (a traceback may follow it)


class Supervisor:
    def __init__(self, *, quiet: bool = False, grace: float = 3.0, stream=None,
                 log: str | None = None, log_mode: str = "w"):
        self.quiet = quiet
        # log_mode "a": a restart continues the run's log
        self.log = open(log, log_mode, encoding="utf-8") if log else None
        self._bar_logged: str | None = None
        self.grace = grace
        self.stream = stream or sys.stdout
        self.procs: dict[str, Proc] = {}
        self.progress: dict = {}
        self._lock = threading.Lock()
        self._bar_shown = False
        self._samples: collections.deque = collections.deque()   # (wall, step) of PROGRESS lines
        self._started = time.monotonic()
        self._hinted = False
        self.failure: str | None = None
        self.blame: tuple[str, str] | None = None   # (process, what happened): a BLAME line
        self.context: str | None = None   # where the failed process was (module docstring)

    # -- output -------------------------------------------------------------------------
    def _log(self, text: str):
        if self.log is not None:
            self.log.write(text + "\n")
            self.log.flush()

    def _emit(self, text: str, *, show: bool = True, stream=None):
        """Log ``text``; unless ``show`` is false also print it (to ``stream``, default the
        supervisor's), clearing the progress bar from the terminal first."""
        with self._lock:
            self._log(text)
            if not show:
                return
            if self._bar_shown and self.stream.isatty():
                self.stream.write("\r\033[K")
                self.stream.flush()
            out = stream or self.stream
            out.write(text + "\n")
            out.flush()
            self._bar_shown = False

    def note(self, text: str, *, show: bool = True, stream=None):
        """A line of the launcher's own: logged, and printed unless ``show`` is false."""
        self._emit(text, show=show, stream=stream)

    def _log_bar(self):
        """The progress bar's latest state, to the log only (how far the run got)."""
        line = self._bar_text()
        if line is not None and line != self._bar_logged:
            self._bar_logged = line
            with self._lock:
                self._log(line)

    def close_log(self):
        """Close run.log; a reader thread's later line is then only printed."""
        with self._lock:
            if self.log is not None:
                self.log.close()
                self.log = None

    def _rate(self) -> float:
        """Steps per second over the last RATE_WINDOW s of the run's wall time, NaN before two
        reports.  Not the rate since the start: with a cold numba cache the first step
        includes a minute or more of compiling, which would inflate the ETA for most of the
        run (134776 s at step 1 and 70433 s at step 2 of the quickstart, which ended 30 s
        later)."""
        s = self._samples
        while len(s) > 2 and s[-1][0] - s[1][0] >= RATE_WINDOW:
            s.popleft()
        (w0, k0), (w1, k1) = s[0], s[-1]
        return (k1 - k0) / (w1 - w0) if len(s) > 1 and w1 > w0 else float("nan")

    def _bar_text(self) -> str | None:
        p = self.progress
        if not p:
            return None
        frac = min(1.0, p["t"] / p["end"]) if p["end"] else 0.0
        rate = self._rate()
        eta = (p["steps"] - p["step"]) / rate if rate > 0 else float("nan")
        width = 30
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        line = (f"[{bar}] t = {p['t']:.4g}/{p['end']:.4g} s  step {p['step']}/{p['steps']}  "
                + (f"{rate:.1f}" if rate == rate else "--") + " steps/s  ETA "
                + (f"{eta:.0f} s" if eta == eta else "--"))
        return line

    def _bar(self):
        line = self._bar_text()
        if line is None or self.quiet:
            return
        with self._lock:
            if self.stream.isatty():
                self.stream.write("\r\033[K" + line)
                self._bar_shown = True
            else:
                self.stream.write(line + "\n")
            self.stream.flush()

    def _read(self, proc: Proc):
        last_bar = 0.0
        for raw in proc.popen.stdout:
            line = raw.rstrip("\n")
            if line.startswith("PROGRESS "):
                try:
                    self.progress = json.loads(line[9:])
                except ValueError:
                    continue
                self._samples.append((self.progress["wall"], self.progress["step"]))
                now = time.monotonic()
                if now - last_bar > (0.2 if self.stream.isatty() else 5.0):
                    last_bar = now
                    self._bar()
                continue
            if line.startswith("BLAME "):
                who, _, what = line[6:].partition(" ")
                self.blame = (who, what)
                continue
            proc.tail.append(line)
            if "ERROR" in line:
                proc.error = line
            self._emit(f"[{proc.name}] {line}", show=not self.quiet or "ERROR" in line
                       or line.startswith(("warning:", "event:")))

    # -- lifecycle ----------------------------------------------------------------------
    def start(self, name: str, argv: list[str], env: dict | None = None):
        proc = Proc(name=name, argv=argv)
        full_env = dict(os.environ, PYTHONUNBUFFERED="1", **(env or {}))
        proc.popen = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, text=True, env=full_env,
                                      start_new_session=True)
        proc.reader = threading.Thread(target=self._read, args=(proc,), daemon=True)
        proc.reader.start()
        self.procs[name] = proc

    def terminate_all(self, *, except_: tuple[str, ...] = ()):
        alive = [p for n, p in self.procs.items() if n not in except_ and p.popen.poll() is None]
        for p in alive:
            p.stopped = True
            try:
                p.popen.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
        t_end = time.monotonic() + self.grace
        for p in alive:
            try:
                p.popen.wait(timeout=max(0.05, t_end - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.popen.pid, signal.SIGKILL)
                p.popen.wait()

    def _poll(self) -> dict:
        """Exit code (None: running) of every process; records when each exit was first seen."""
        codes = {n: p.popen.poll() for n, p in self.procs.items()}
        now = time.monotonic()
        for n, c in codes.items():
            if c is not None and self.procs[n].exited is None:
                self.procs[n].exited = now
        return codes

    def _culprit(self, failed: list[str], codes: dict, primary: str) -> str:
        """The failed process to name: a cause before a consequence, then the first to exit
        (a participant before the coordinator when both were seen in the same poll)."""
        return min(failed, key=lambda n: (codes[n] == PARTNER_FAILED, self.procs[n].exited,
                                          n == primary))

    def wait(self, *, primary: str = "coordinator", finish_timeout: float = 15.0) -> int:
        """Wait for the run; returns 0 only if every process exited 0."""
        try:
            while True:
                codes = self._poll()
                failed = [n for n, c in codes.items() if c not in (None, 0)]
                if failed and all(codes[n] == PARTNER_FAILED for n in failed):
                    # a consequence can exit before its cause: the coordinator has the failed
                    # participant's error reply before that one exits, a participant sees the
                    # coordinator's session close before the coordinator has written its summary
                    t_end = time.monotonic() + CAUSE_WAIT
                    while time.monotonic() < t_end and None in codes.values() and all(
                            c in (None, 0, PARTNER_FAILED) for c in codes.values()):
                        time.sleep(0.05)
                        codes = self._poll()
                    failed = [n for n, c in codes.items() if c not in (None, 0)]
                if failed:
                    name, how = self._culprit(failed, codes, primary), None
                    if (codes[name] == PARTNER_FAILED and self.blame
                            and codes.get(self.blame[0], 0) is None):
                        # only consequences, and the one the coordinator blames still runs
                        name, how = self.blame[0], f"{self.blame[1]}; it is still running " \
                                                   f"(hung): stopped"
                    elif (codes[name] == PARTNER_FAILED and name != primary
                          and codes.get(primary, 0) is None):
                        # the participants lost the coordinator's session, which still runs
                        name, how = primary, ("did not answer: the participants lost its Zenoh "
                                              "session; it is still running (hung): stopped")
                    self._report_failure(name, codes[name], how)
                    # let the coordinator finish its output if it is still alive: it sees the
                    # failure and stops the others itself (stopped first, a participant failed
                    # its phase, and the coordinator stored that as the reason); after
                    # CAUSE_WAIT, stopping them releases a coordinator waiting on one
                    coord = self.procs.get(primary)
                    if coord is not None and name != primary and coord.popen.poll() is None:
                        try:
                            coord.popen.wait(timeout=CAUSE_WAIT)
                        except subprocess.TimeoutExpired:
                            self.terminate_all(except_=(primary,))
                            try:
                                coord.popen.wait(timeout=self.grace + 2.0)
                            except subprocess.TimeoutExpired:
                                pass
                    self.terminate_all()
                    self._join_readers()
                    self._report_others(name)
                    self.context = self._context(name, how, primary)
                    return 1
                if codes.get(primary) == 0:
                    t_end = time.monotonic() + finish_timeout
                    while time.monotonic() < t_end and any(
                            p.popen.poll() is None for p in self.procs.values()):
                        time.sleep(0.05)
                    codes = {n: p.popen.poll() for n, p in self.procs.items()}
                    if any(c != 0 for c in codes.values()):
                        bad = [n for n, c in codes.items() if c != 0]
                        self._report_failure(bad[0], codes[bad[0]])
                        self.terminate_all()
                        self._join_readers()
                        return 1
                    self._join_readers()
                    self._bar()
                    self._log_bar()
                    if self._bar_shown:
                        with self._lock:
                            self.stream.write("\n")
                            self.stream.flush()
                            self._bar_shown = False
                    return 0
                self._compile_hint()
                time.sleep(0.05)
        except KeyboardInterrupt as e:   # Ctrl-C, or a signal given to interrupt_on
            signum = e.args[0] if e.args else signal.SIGINT
            name = signal.Signals(signum).name
            self.failure = f"stopped by {name}"
            self._log_bar()
            self._emit(f"interrupted by {name}: stopping all processes")
            self.terminate_all()
            self._join_readers()
            return 128 + signum

    def _compile_hint(self):
        if (self._hinted or self.quiet or self.progress
                or time.monotonic() - self._started < COMPILE_HINT_AFTER):
            return
        self._hinted = True
        self._emit("first step still running: on a cold numba cache (a fresh install, or a "
                   "changed kernel) the solvers compile their kernels now, about 2 min on 2 "
                   "cores for the quickstart; later runs load them from the cache")

    def _join_readers(self):
        for p in self.procs.values():
            if p.reader is not None:
                p.reader.join(timeout=2.0)

    @staticmethod
    def _how(code) -> str:
        return f"was killed by signal {-code}" if code is not None and code < 0 else \
            f"exited with code {code}"

    def _report_failure(self, name: str, code, how: str | None = None):
        self._log_bar()
        proc = self.procs[name]
        if proc.reader is not None and code is not None:
            proc.reader.join(timeout=1.0)
        how = how or self._how(code)
        tail = "\n".join(f"    {line}" for line in proc.tail) or "    (no output)"
        self.failure = f"process {name!r} {how}"
        self._emit(f"FAILED: process {name!r} {how}. Last log lines:\n{tail}")

    def _context(self, name: str, how: str | None, primary: str) -> str | None:
        """Where ``name`` was when it failed, as the others saw it (module docstring)."""
        if name != primary:
            if how is None and self.blame is not None and self.blame[0] == name:
                return f"as the coordinator saw it: {name} {self.blame[1]}"
            return None
        own = self.procs[name].error
        if own is not None and "(the coordinator was " in own:   # its error says where it was
            return "it was " + own.rsplit("(the coordinator was ", 1)[1].rstrip(")")
        seen = []
        for n, p in self.procs.items():
            line = next((x for x in reversed(p.tail) if "(the last request was " in x), None)
            if n != name and line is not None:
                seen.append(f"{n} {line.rsplit('(the last request was ', 1)[1].rstrip(')')}")
        return "its last requests: " + "; ".join(seen) if seen else None

    def _report_others(self, name: str):
        """One line on the processes besides the one named that did not exit 0."""
        others = []
        for n, p in self.procs.items():
            code = p.popen.poll()
            if n == name or code == 0:
                continue
            if p.stopped:
                others.append(f"{n!r} stopped by the launcher")
            else:
                last = next((line for line in reversed(p.tail) if "ERROR" in line),
                            p.tail[-1] if p.tail else "")
                others.append(f"{n!r} {self._how(code)}" + (f" ({last})" if last else ""))
        if others:
            self._emit("also: " + "; ".join(others))
