"""Handshake, phase order and failure handling of the coordinator, over local Zenoh."""
import json

import h5py
import numpy as np
import pytest

from coupling.coordinator import phase_plan

PHASES = {"fluid_1_5", "fluid_apply_1_5", "structure_6", "fluid_apply"}


def expected_trace(n_steps, output_every):
    """(step, phase, process) rows: apply of step n merged into the fluid phase of step n+1,
    except on output steps (and the last), which apply their own motion before the output."""
    rows = []
    for n in range(1, n_steps + 1):
        merged = n > 1 and (n - 1) % output_every != 0
        rows.append((n, "fluid_apply_1_5" if merged else "fluid_1_5", "fluid"))
        rows.append((n, "structure_6", "structure"))
        if n % output_every == 0 or n == n_steps:
            rows.append((n, "fluid_apply", "fluid"))
    return rows


def test_phase_plan_keeps_the_pms_order():
    coupled = ("fluid", "structure")
    assert phase_plan(coupled, motion_pending=False, apply_now=False) == [
        ("fluid", "fluid_1_5", None), ("structure", "structure_6", 0)]
    assert phase_plan(coupled, motion_pending=True, apply_now=True) == [
        ("fluid", "fluid_apply_1_5", -1), ("structure", "structure_6", 0),
        ("fluid", "fluid_apply", 0)]
    assert phase_plan(("fluid",)) == [("fluid", "fluid_1_4", 0)]


def test_phase_order_is_enforced_and_traced(run_toys):
    r = run_toys()
    assert r.code == 0, r.log
    with h5py.File(r.out / "results.h5", "r") as f:
        phase = [p.decode() for p in f["trace/phase"][:]]
        proc = [p.decode() for p in f["trace/process"][:]]
        step = f["trace/step"][:]
        start, end = f["trace/start"][:], f["trace/end"][:]
        assert len(f["fluid/frames"]) == len(f["structure/frames"]) == 5  # t = 0, 5, 10, 15, 20 ms
        tip = f["monitors/tip"][:]
    n_steps = 20
    want = expected_trace(n_steps, output_every=5)  # dt 1 ms, output every 5 ms
    assert list(zip(step.tolist(), phase, proc)) == want
    assert len(want) == 2 * n_steps + 4  # two control round trips per step, one more per output
    proc_a = np.array(proc)
    for p in ("fluid", "structure"):  # one request at a time per process, in PMS order
        k = np.flatnonzero(proc_a == p)
        assert np.all(start[k][1:] >= end[k][:-1]), f"{p}: a phase sent before the last answered"
    # the requests overlap (the work is ordered by the step-tagged data instead): the
    # structure's request of step n goes out with the fluid's, and the fluid's merged request of
    # step n+1 before the structure has answered step n
    rows = {(st, ph): k for k, (st, ph) in enumerate(zip(step.tolist(), phase))}
    for n in range(1, n_steps + 1):
        f = rows.get((n, "fluid_apply_1_5"), rows.get((n, "fluid_1_5")))
        s6 = rows[(n, "structure_6")]
        assert start[s6] < end[f]
        nxt = rows.get((n + 1, "fluid_apply_1_5"))
        if nxt is not None:
            assert start[nxt] < end[s6]
    # the 'every = 2' monitor is written on even steps only
    assert np.isnan(tip[0::2]).all() and np.isfinite(tip[1::2]).all()
    s = json.loads((r.out / "summary.json").read_text())
    assert s["status"] == "ok" and s["steps"] == n_steps
    assert set(s["phase_seconds"]) == PHASES
    c = s["coupling"]
    assert c["steps_measured"] == n_steps - 1  # step 1 (one-time costs) is not measured
    assert c["control_round_trips"] == sum(1 for row in want if row[0] > 1)
    assert 0.0 < c["share"] <= 1.0 and c["exchange_seconds"] > 0.0
    # the overlapped processes' walls are not added up: each one's idle time is what is left
    # of the window besides its phases and the output (it was the sum of both, < 0 here)
    assert set(c["processes"]) == {"fluid", "structure"}
    for q in c["processes"].values():
        assert 0.0 < q["busy_seconds"] and q["idle_seconds"] >= 0.0
        assert q["busy_seconds"] + q["idle_seconds"] + c["output_seconds"] == pytest.approx(
            c["step_seconds"])
    crit = c["processes"][c["critical_process"]]
    assert crit["busy_seconds"] - crit["exchange_seconds"] == max(
        q["busy_seconds"] - q["exchange_seconds"] for q in c["processes"].values())
    assert c["control_seconds"] == crit["idle_seconds"] >= 0.0
    assert c["share"] == pytest.approx((c["exchange_seconds"] + c["mapping_seconds"]
                                        + c["volume_correction_seconds"]) / c["step_seconds"])
    assert set(s["process_seconds"]) == {"fluid", "structure"}
    assert "tip" in s["monitors"] and "ke" in s["monitors"]


def test_single_solver_scene_runs_only_its_phase(run_toys):
    def fluid_only(d):
        del d["structure"]
        d["output"]["monitors"] = d["output"]["monitors"][:1]
    r = run_toys(edit=fluid_only, participants=("fluid",))
    assert r.code == 0, r.log
    with h5py.File(r.out / "results.h5", "r") as f:
        assert {p.decode() for p in f["trace/phase"][:]} == {"fluid_1_4"}
        assert "structure" not in f


def test_killed_participant_stops_run_quickly_and_output_stays_readable(run_toys):
    r = run_toys(env={"TOY_FAULT": "die:12", "TOY_FAULT_PROC": "structure"},
                 edit=lambda d: d["scene"].update(end_time=5.0))
    assert r.code != 0
    assert r.seconds < 10.0
    assert "process 'structure' exited with code 9" in r.log
    with h5py.File(r.out / "results.h5", "r") as f:  # readable, with the frames written so far
        assert len(f["fluid/frames"]) >= 2
    s = json.loads((r.out / "summary.json").read_text())
    assert s["status"] == "error" and s["steps"] == 11


def test_hanging_participant_hits_the_step_timeout(run_toys):
    def edit(d):
        d["scene"]["end_time"] = 5.0
        d.setdefault("transport", {})["step_timeout"] = 2.0
    r = run_toys(env={"TOY_FAULT": "hang:3", "TOY_FAULT_PROC": "fluid"}, edit=edit)
    assert r.code != 0 and r.seconds < 15.0
    # the hung fluid is blamed, not the coordinator that gave up on it
    assert r.failure.startswith("process 'fluid' did not answer 'phase' fluid_"), r.log
    assert "of step 3 within the 2 s limit (transport.step_timeout; waited 2." in r.failure
    assert r.failure.endswith("it is still running (hung): stopped"), r.log


def test_solver_exception_is_reported_with_its_message(run_toys):
    r = run_toys(env={"TOY_FAULT": "raise:4", "TOY_FAULT_PROC": "structure"})
    assert r.code != 0
    assert "toy failure at step 4" in r.log


def test_truncated_message_is_a_clear_error(run_toys):
    r = run_toys(env={"TOY_FAULT": "truncate:3", "TOY_FAULT_PROC": "structure"})
    assert r.code != 0 and r.seconds < 15.0
    assert "truncated or malformed message" in r.log


def test_foreign_message_is_a_clear_error(run_toys):
    r = run_toys(env={"TOY_FAULT": "foreign:3", "TOY_FAULT_PROC": "structure"})
    assert r.code != 0 and r.seconds < 15.0
    assert "foreign message" in r.log and "run id 'other'" in r.log


def test_partner_waiting_for_data_is_not_blamed(run_toys):
    """The structure's request of a step goes out with the fluid's, so the structure is
    waiting for the loads when the fluid fails: the failure named is the fluid's, and the
    structure gives its phase up and stops cleanly (exit 0)."""
    r = run_toys(env={"TOY_FAULT": "raise:4", "TOY_FAULT_PROC": "fluid"})
    assert r.code != 0
    assert "toy failure at step 4" in r.log
    assert "process 'structure' exited" not in r.log, r.log
    assert "given up" in r.log
