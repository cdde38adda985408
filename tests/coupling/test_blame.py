"""Whom the launcher blames: the process that failed first for a reason of its own, not the
one that stopped because of it (exit code PARTNER_FAILED), whichever of them exited first."""
import io
import os
import sys
import textwrap
import time
from pathlib import Path

from coupling.participant import PARTNER_FAILED
from coupling.supervisor import Supervisor, free_ports

ROOT = Path(__file__).resolve().parents[2]
TOY = ROOT / "tests/coupling/toy_participant.py"

# a stand-in process: `mark(name)` and `wait_for(name)` synchronise it with the others over
# files in DIR, so that the order of the exits does not depend on the machine's load
PRELUDE = """
import os, sys, time
DIR = sys.argv[1]
def mark(name):
    open(os.path.join(DIR, name), "w").close()
def wait_for(name):
    while not os.path.exists(os.path.join(DIR, name)):
        time.sleep(0.01)
print("ready", flush=True)
"""


def run_dummies(tmp_path, **scripts):
    """Supervise one `python -c` process per keyword (name=script); returns (code, log, sup)."""
    sup = Supervisor(stream=io.StringIO(), grace=1.0)
    for name, body in scripts.items():
        sup.start(name, [sys.executable, "-c", PRELUDE + textwrap.dedent(body), str(tmp_path)])
    code = sup.wait()
    return code, sup.stream.getvalue(), sup


# the coordinator's failure of its own: the participants see its session close (and exit)
# before it has written its summary and exited
COORDINATOR_RAISES = """
    print("Traceback (most recent call last):")
    print("OverflowError: cannot convert float infinity to integer")
    print("ERROR: OverflowError: cannot convert float infinity to integer", flush=True)
    mark("session_closed")
    wait_for("fluid_gone")
    time.sleep(0.5)
    sys.exit(1)
"""
FLUID_LOSES_COORDINATOR = f"""
    wait_for("session_closed")
    print("ERROR: the coordinator disappeared; stopping", flush=True)
    mark("fluid_gone")
    sys.exit({PARTNER_FAILED})
"""
IDLE = """
    time.sleep(60)
"""


def test_coordinator_failing_first_is_named_not_the_participant_that_lost_it(tmp_path):
    code, log, sup = run_dummies(tmp_path, coordinator=COORDINATOR_RAISES,
                                 fluid=FLUID_LOSES_COORDINATOR, structure=IDLE)
    assert code == 1
    assert sup.failure == "process 'coordinator' exited with code 1", log
    failed = log[log.index("FAILED"):]
    assert failed.startswith("FAILED: process 'coordinator' exited with code 1. Last log lines:")
    assert "ERROR: OverflowError" in failed.split("also:")[0]   # its own last lines
    assert (f"also: 'fluid' exited with code {PARTNER_FAILED} (ERROR: the coordinator "
            f"disappeared; stopping); 'structure' stopped by the launcher") in log, log


# a fluid blow-up: the fluid replies with its error, the coordinator stops the run; the
# coordinator's exit may be seen first (it had the reply before the fluid exits)
FLUID_BLOWS_UP = """
    print("ERROR: FluidBlowUp: step 249: particle 17 moved 0.04 m > 1 h in one step",
          flush=True)
    mark("replied")
    wait_for("coordinator_gone")
    time.sleep(0.5)
    sys.exit(1)
"""
COORDINATOR_REACTS = f"""
    wait_for("replied")
    print("ERROR at coupling step 250 (t = 0.25 s): process 'fluid' failed: FluidBlowUp: ...",
          flush=True)
    mark("coordinator_gone")
    sys.exit({PARTNER_FAILED})
"""


def test_participant_failing_is_named_even_if_the_coordinator_exits_first(tmp_path):
    code, log, sup = run_dummies(tmp_path, coordinator=COORDINATOR_REACTS, fluid=FLUID_BLOWS_UP)
    assert code == 1
    assert sup.failure == "process 'fluid' exited with code 1", log
    assert "Last log lines:\n    ready\n    ERROR: FluidBlowUp: step 249" in log
    assert f"also: 'coordinator' exited with code {PARTNER_FAILED} (ERROR at coupling step 250" \
        in log, log


def test_participant_failing_first_is_named_when_the_coordinator_then_exits_1(tmp_path):
    """An exit code of its own (not PARTNER_FAILED) after the participant's: the first one is
    named."""
    fluid = """
        print("ERROR: FluidBlowUp: step 249: particle 17 has a non-finite state", flush=True)
        mark("fluid_gone")
        sys.exit(1)
    """
    coordinator = """
        wait_for("fluid_gone")
        time.sleep(0.5)
        print("ERROR at coupling step 250 (t = 0.25 s): process 'fluid' did not answer",
              flush=True)
        sys.exit(1)
    """
    code, log, sup = run_dummies(tmp_path, coordinator=coordinator, fluid=fluid, structure=IDLE)
    assert code == 1
    assert sup.failure == "process 'fluid' exited with code 1", log
    assert "also: 'coordinator' exited with code 1 (ERROR at coupling step 250" in log, log


def test_only_consequences_name_the_first_of_them(tmp_path):
    """With no cause seen within CAUSE_WAIT, the first consequence is named all the same."""
    code, log, sup = run_dummies(
        tmp_path, coordinator=f"wait_for('fluid_gone'); sys.exit({PARTNER_FAILED})",
        fluid=f"print('ERROR: the coordinator disappeared; stopping'); mark('fluid_gone'); "
              f"sys.exit({PARTNER_FAILED})")
    assert code == 1
    assert sup.failure == f"process 'fluid' exited with code {PARTNER_FAILED}", log


def test_participants_that_lost_a_running_coordinator_name_it_hung(tmp_path):
    """A coordinator stopped by SIGSTOP: the participants lose its session (the Zenoh lease)
    and exit PARTNER_FAILED while it still runs; it is named, as hung (the fluid was named,
    test_faults.py), with the last request each participant had."""
    code, log, sup = run_dummies(
        tmp_path, coordinator=IDLE,
        fluid="print('ERROR: the coordinator disappeared; stopping (the last request was "
              f"\\'phase\\' fluid_1_5 of step 9, answered)'); sys.exit({PARTNER_FAILED})")
    assert code == 1
    assert sup.failure == ("process 'coordinator' did not answer: the participants lost its "
                           "Zenoh session; it is still running (hung): stopped"), log
    assert sup.context == "its last requests: fluid 'phase' fluid_1_5 of step 9, answered", log


def test_a_participant_the_coordinator_blames_is_named_hung_while_it_still_runs(tmp_path):
    """A hung participant fails no exit of its own: the coordinator's BLAME line names it."""
    coordinator = f"""
        print("ERROR at coupling step 7 (t = 0.007 s): process 'fluid' did not answer ...")
        print("BLAME fluid did not answer 'phase' fluid_1_5 of step 7 within the 120 s limit "
              "(transport.step_timeout; waited 120.0 s)", flush=True)
        sys.exit({PARTNER_FAILED})
    """
    code, log, sup = run_dummies(tmp_path, coordinator=coordinator, fluid=IDLE, structure=IDLE)
    assert code == 1
    assert sup.failure == ("process 'fluid' did not answer 'phase' fluid_1_5 of step 7 within "
                           "the 120 s limit (transport.step_timeout; waited 120.0 s); it is "
                           "still running (hung): stopped"), log
    assert "BLAME" not in log
    assert (f"also: 'coordinator' exited with code {PARTNER_FAILED} (ERROR at coupling step 7"
            in log), log
    assert "'structure' stopped by the launcher" in log


def test_a_blamed_participant_that_exited_is_named_by_its_exit(tmp_path):
    """The BLAME line does not override an exit of the participant's own (killed, here)."""
    code, log, sup = run_dummies(
        tmp_path, fluid="mark('gone'); os.kill(os.getpid(), 9)",
        coordinator=f"""
            wait_for("gone")
            print("BLAME fluid disappeared during 'phase' fluid_1_5 of step 7: ...", flush=True)
            sys.exit({PARTNER_FAILED})
        """)
    assert code == 1
    assert sup.failure == "process 'fluid' was killed by signal 9", log


# -- the real coordinator with the toy participants ----------------------------------------

def run_coordinator(tmp_path, patch="", env=None):
    """The coordinator (``patch`` run first in its process) and the two toy participants on
    tests/coupling/scenes/toy_coupled.toml; returns (code, log, sup)."""
    names = ("coordinator", "fluid", "structure")
    common = [str(ROOT / "tests/coupling/scenes/toy_coupled.toml"),
              "--run-id", f"blame-{os.getpid()}-{time.time_ns()}"]
    for n, port in zip(names, free_ports(len(names))):
        common += ["--endpoint", f"{n}=tcp/127.0.0.1:{port}"]
    environ = {"PYTHONPATH": str(ROOT), **(env or {})}
    sup = Supervisor(stream=io.StringIO())
    coordinator = ("import sys\nimport coupling.coordinator as c\n" + textwrap.dedent(patch)
                   + "sys.exit(c.main(sys.argv[1:]))")
    sup.start("coordinator", [sys.executable, "-c", coordinator] + common
              + ["--out", str(tmp_path / "out")], environ)
    for n in names[1:]:
        sup.start(n, [sys.executable, str(TOY), n] + common, environ)
    return sup.wait(), sup.stream.getvalue(), sup


def test_coordinator_error_at_run_time_is_named(tmp_path):
    """The probe's case: a scene value that makes the coordinator raise in the time loop (was
    `[output] interval = inf`); the participants then exit "coordinator disappeared"."""
    code, log, sup = run_coordinator(tmp_path, patch="""
        due = c.Coordinator._output_due
        def _output_due(self, step):
            if step == 3:
                raise OverflowError("cannot convert float infinity to integer")
            return due(self, step)
        c.Coordinator._output_due = _output_due
    """)
    assert code == 1
    assert sup.failure == "process 'coordinator' exited with code 1", log
    assert "ERROR: OverflowError: cannot convert float infinity to integer" in \
        log[log.index("FAILED"):], log


def test_participant_error_is_named_and_the_coordinator_says_its_coupling_step(tmp_path):
    code, log, sup = run_coordinator(tmp_path, env={"TOY_FAULT": "raise:4",
                                                    "TOY_FAULT_PROC": "fluid"})
    assert code == 1
    assert sup.failure == "process 'fluid' exited with code 1", log
    assert "ERROR at coupling step 4 (t = 0.004 s): process 'fluid' failed: RuntimeError: " \
           "toy failure at step 4" in log, log
