"""Faults at every phase (issue 29): a kill -9, a SIGSTOP (a hang) or a raised error injected by
the test hook (PMSFSI_FAULT, coupling/faults.py) into a process of the coarse quickstart
stops the run within the stated time (benchmarks/faults.py LIMIT), the launcher names the
process, the phase and what happened, results.h5 and the last checkpoint stay readable and a
restart from it completes (status ok, every step's monitor row).

These are a subset of the full table of benchmarks/faults.py (every kind x every phase of
every process, about 25 min): each kind at least twice, each phase at least once, the
coordinator's three kinds once each.
"""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import faults as bench  # noqa: E402  (benchmarks/faults.py)

from coupling import faults  # noqa: E402

#: (kind, process, phase, step): see bench.CASES for why these steps
SUBSET = [
    ("kill", "fluid", "fluid_apply_1_5", 10),
    ("kill", "coordinator", "checkpoint", 12),
    ("kill", "structure", "setup", 0),
    ("stop", "structure", "structure_6", 10),
    ("stop", "coordinator", "step", 10),
    ("raise", "fluid", "fluid_1_5", 9),
    ("raise", "fluid", "fluid_apply", 12),
    ("raise", "coordinator", "output", 12),
    ("raise", "structure", "checkpoint", 12),
]


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    """One run of the scene without fault and with the default timeouts: on a cold numba cache
    it compiles the kernels, which the 3 s step_timeout of the fault runs would not allow."""
    out = tmp_path_factory.mktemp("warm")
    r = bench.launch(bench.QUICKSTART, "--out", out, *bench.SETS[:6])
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.parametrize("kind,process,phase,step", SUBSET,
                         ids=[f"{k}-{p}-{ph}" for k, p, ph, _ in SUBSET])
def test_fault_stops_the_run_names_it_and_the_run_restarts(warm, tmp_path, kind, process,
                                                           phase, step):
    r = bench.run_case(kind, process, phase, step, tmp_path)
    out = r.output[-4000:]
    assert r.code != 0, out
    assert r.seconds <= bench.LIMIT[kind], (r.seconds, out)
    assert r.named_process, r.message
    assert r.named_phase, r.message if process != "coordinator" or kind == "raise" else out
    assert r.says_what, (bench.SAYS[kind], out)
    assert r.h5_rows is not None, out
    if phase == "setup":
        assert r.checkpoint is None and r.restart == "refused (no checkpoint)", r.restart
        return
    # the last complete checkpoint is the last one before the fault (every 4 steps; a fault
    # in the checkpoint of step 12 leaves that of step 8)
    assert r.checkpoint == (step - 1) // bench.EVERY * bench.EVERY, r.checkpoint
    assert r.checkpoint_ok
    assert r.h5_rows >= r.checkpoint, r.h5_rows
    assert r.restart == "ok", r.restart


def test_the_hook_is_off_by_default_and_refuses_a_bad_value(monkeypatch):
    monkeypatch.delenv(faults.ENV, raising=False)
    assert not isinstance(faults.from_env("fluid"), faults.Fault)
    monkeypatch.setenv(faults.ENV, "fluid:fluid_1_5:9:raise")
    assert faults.from_env("structure").__class__ is not faults.Fault
    fault = faults.from_env("fluid")
    assert fault == faults.Fault(process="fluid", phase="fluid_1_5", step=9, kind="raise")
    fault.at("fluid_1_5", 8)          # another step, another phase: nothing
    fault.at("structure_6", 9)
    with pytest.raises(faults.FaultInjected, match="fluid:fluid_1_5:9:raise"):
        fault.at("fluid_1_5", 9)
    for bad, says in [("fluid:fluid_1_5:9", "PROCESS:PHASE:STEP:KIND"),
                      ("solid:fluid_1_5:9:kill", "process must be one of"),
                      ("fluid:fluid_1_5:9:crash", "kind must be one of"),
                      ("fluid:fluid_1_5:nine:kill", "step must be an integer"),
                      ("fluid::9:kill", "phase not empty")]:
        with pytest.raises(ValueError, match=says):
            faults.parse(bad)
