"""Faults at every phase (issue 29): one command, its table.

    python benchmarks/faults.py [--kinds kill,stop,raise] [--only PROCESS:PHASE] [--markdown]

Runs the coarse quickstart (dx 0.01 m, 20 steps of 0.5 ms: checkpoints at steps 4, 8, 12 and
16, frames at 6, 12, 18 and 20, ``transport.step_timeout`` 3 s) once per fault of the test
hook (``PMSFSI_FAULT``, coupling/faults.py): kill -9, SIGSTOP (a hang) and a raised error,
in each process at each phase it runs, the handshake's ``setup`` included.  For each it
checks that the run fails, how long after the fault the launcher returned, that its message
names the process, the phase (or, for the coordinator, which has no one to say it, the step
the participants last had) and what happened ('killed' / 'hung' / the error), that
results.h5 opens and its monitors are readable, that the last checkpoint loads, and that
``launch.py --restart`` from it completes with status ok.  A fault before the first
checkpoint leaves nothing to restart from: the restart must be refused with the reason.

A full table takes about 25 min on 2 cores with a warm numba cache (run a short quickstart
first); tests/coupling/test_faults.py runs a subset of these cases.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import h5py

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coupling import checkpoint as ckpt  # noqa: E402
from coupling.faults import ENV  # noqa: E402

QUICKSTART = ROOT / "configs/quickstart.toml"
STEP_TIMEOUT = 3.0
#: 20 steps of 0.5 ms; checkpoints every 4 steps, frames every 6 (and the last step)
SETS = ["--end-time", "0.01", "--set", "fluid.dx=0.01", "--set", "output.interval=0.003",
        "--set", "output.checkpoint_interval=0.002",
        "--set", f"transport.step_timeout={STEP_TIMEOUT:g}",
        "--set", "transport.first_steps_timeout=120"]
N_STEPS, EVERY = 20, 4
#: (process, phase, step) of every case: each phase a process runs, at a step it runs it
#: (fluid_1_5 follows a step that applied its motion: 8 wrote a checkpoint; steps 10 and 11
#: carry the motion over; 12 writes a frame and then a checkpoint)
CASES = [
    ("fluid", "setup", 0), ("fluid", "fluid_1_5", 9), ("fluid", "fluid_apply_1_5", 10),
    ("fluid", "fluid_apply", 12), ("fluid", "output", 12), ("fluid", "checkpoint", 12),
    ("structure", "setup", 0), ("structure", "structure_6", 10), ("structure", "output", 12),
    ("structure", "checkpoint", 12),
    ("coordinator", "setup", 0), ("coordinator", "step", 10), ("coordinator", "fluid_1_5", 9),
    ("coordinator", "fluid_apply_1_5", 10), ("coordinator", "structure_6", 10),
    ("coordinator", "fluid_apply", 12), ("coordinator", "output", 12),
    ("coordinator", "checkpoint", 12),
]
KINDS = ("kill", "stop", "raise")
#: what the message must say of each kind
SAYS = {"kill": "killed by signal 9", "stop": "hung", "raise": "FaultInjected"}
#: the stated limits: seconds from the fault to the launcher's exit.  A hang is seen after
#: transport.step_timeout (a participant) or the Zenoh lease, 10 s (the coordinator, and any
#: process in the handshake, whose limit is minutes); then the launcher stops the others
#: (grace 3 s) and a Zenoh session may take its own 10 s to close towards a stopped peer
LIMIT = {"kill": 15.0, "raise": 15.0, "stop": 35.0}


def launch(*args, env=None, timeout=600):
    environ = {k: v for k, v in os.environ.items() if k != ENV}
    environ.update(env or {})
    return subprocess.run([sys.executable, str(ROOT / "launch.py"), *map(str, args), "--quiet"],
                          capture_output=True, text=True, timeout=timeout, env=environ)


@dataclass
class Result:
    kind: str
    process: str
    phase: str
    step: int
    code: int
    seconds: float            # from the fault to the launcher's exit
    message: str              # the launcher's "run failed: ..." line
    named_process: bool
    named_phase: bool
    says_what: bool
    h5_rows: int | None       # monitor rows readable in results.h5 after the fault
    checkpoint: int | None    # the last complete checkpoint's step
    checkpoint_ok: bool
    restart: str              # "ok", "refused (no checkpoint)" or what went wrong
    output: str               # the launcher's whole output, for a failed check

    @property
    def ok(self) -> bool:
        restart_ok = self.restart == "ok" if self.checkpoint is not None else \
            self.restart.startswith("refused")
        return (self.code != 0 and self.seconds <= LIMIT[self.kind] and self.named_process
                and self.named_phase and self.says_what and self.h5_rows is not None and self.checkpoint_ok
                and restart_ok)


def _fault_wall(run: Path) -> float | None:
    m = re.search(r"fault injected \(PMSFSI_FAULT\): .* \(wall ([0-9.]+)\)",
                  (run / "run.log").read_text())
    return float(m.group(1)) if m else None


def _h5_rows(run: Path) -> int | None:
    """Monitor rows of results.h5 (every monitor as long as ``step``), None if unreadable."""
    try:
        with h5py.File(run / "results.h5", "r") as f:
            mon = {k: f["monitors"][k][()] for k in f["monitors"]}
            n = len(mon["step"])
            return n if all(len(v) == n for v in mon.values()) else None
    except (OSError, KeyError):
        return None


def _checkpoint_ok(run: Path) -> tuple[int | None, bool]:
    names = ckpt.complete_checkpoints(run)
    if not names:
        return None, True
    try:
        last = ckpt.latest(str(run))
        states = {p: last.state(p) for p in last.record["processes"]}
        return last.step, bool(states) and int(names[-1]) == last.step
    except (OSError, ValueError, KeyError):
        return int(names[-1]), False


def run_case(kind: str, process: str, phase: str, step: int, folder: Path) -> Result:
    """One fault: the run, its checks and the restart (module docstring)."""
    run = folder / f"{process}-{phase}-{kind}"
    r = launch(QUICKSTART, "--out", run, *SETS, env={ENV: f"{process}:{phase}:{step}:{kind}"})
    t_end = time.time()
    text = r.stdout + r.stderr
    fault = _fault_wall(run)
    failed = next((line for line in r.stderr.splitlines() if line.startswith("run failed:")), "")
    seconds = t_end - fault if fault is not None else float("nan")
    if process == "coordinator" and kind != "raise":
        # nothing is left of the coordinator to say its phase: the participants say the step
        # (their last requests) in the launcher's lines
        phase_named = re.search(rf"of step {step}\b", text) is not None
    else:
        # "'phase' fluid_1_5 of step 9", "'setup' of step 0", "it was starting step 10"
        where = rf"starting step {step}\b" if phase == "step" else rf"\b{phase}'? of step {step}\b"
        phase_named = re.search(where, failed) is not None
    rows = _h5_rows(run)
    at, ck_ok = _checkpoint_ok(run)
    if at is None:
        rr = launch("--restart", run)
        restart = "refused (no checkpoint)" if rr.returncode == 2 and "no checkpoint" in \
            rr.stderr else f"rc {rr.returncode}: {rr.stderr.strip()[-200:]}"
    else:
        rr = launch("--restart", run)
        summary = json.loads((run / "summary.json").read_text()) if \
            (run / "summary.json").exists() else {}
        restart = "ok" if rr.returncode == 0 and summary.get("status") == "ok" and \
            summary.get("steps") == N_STEPS and _h5_rows(run) == N_STEPS else \
            f"rc {rr.returncode}: {(rr.stdout + rr.stderr).strip()[-300:]}"
    return Result(kind=kind, process=process, phase=phase, step=step, code=r.returncode,
                  seconds=seconds, message=failed.removeprefix("run failed: "),
                  named_process=f"process {process!r}" in failed,
                  named_phase=phase_named, says_what=SAYS[kind] in text and (
                      kind != "stop" or f"{process!r}" in failed and "hung" in failed),
                  h5_rows=rows, checkpoint=at, checkpoint_ok=ck_ok, restart=restart,
                  output=text)


def short(message: str, width: int = 90) -> str:
    m = message.replace("|", "/")
    return m if len(m) <= width else m[:width - 3] + "..."


def table(results: list[Result], markdown: bool) -> str:
    head = ["fault", "process", "phase (step)", "stopped in s", "named", "message (short)",
            "h5", "last ckpt", "restart"]
    rows = []
    for r in results:
        named = ("process" if r.named_process else "-") + (" + phase" if r.named_phase else "")
        rows.append([r.kind, r.process, f"{r.phase} ({r.step})", f"{r.seconds:.1f}", named,
                     short(r.message), "BAD" if r.h5_rows is None else f"{r.h5_rows} rows",
                     "-" if r.checkpoint is None else
                     f"{r.checkpoint}" + ("" if r.checkpoint_ok else " BAD"), r.restart])
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(row) + " |" for row in rows]
        return "\n".join(lines)
    w = [max(len(str(x)) for x in col) for col in zip(head, *rows)]
    return "\n".join("  ".join(str(x).ljust(n) for x, n in zip(row, w)) for row in [head] + rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--only", default=None, metavar="PROCESS:PHASE")
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    ap.add_argument("--keep", default=None, metavar="DIR", help="keep the runs in DIR")
    args = ap.parse_args(argv)
    cases = [c for c in CASES if args.only is None or f"{c[0]}:{c[1]}" == args.only]
    folder = Path(args.keep or tempfile.mkdtemp(prefix="pmsfsi-faults-"))
    results = []
    for kind in args.kinds.split(","):
        for process, phase, step in cases:
            r = run_case(kind, process, phase, step, folder)
            results.append(r)
            print(f"{'ok ' if r.ok else 'BAD'} {kind} {process} {phase} ({step}): "
                  f"{r.seconds:.1f} s, restart {r.restart}", file=sys.stderr, flush=True)
    print(table(results, args.markdown))
    bad = [r for r in results if not r.ok]
    for r in bad:
        print(f"\nBAD {r.kind} {r.process} {r.phase} ({r.step}):\n{r.output[-3000:]}",
              file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
