"""A participant killed (SIGKILL) or stopped (SIGSTOP) mid-run, from outside: the coordinator
says what happened (it disappeared; it did not answer within a limit, which, with the time
waited) and the launcher blames that participant, not the coordinator that saw it."""
import io
import json
import os
import signal
import sys
import threading
import time
import tomllib
from pathlib import Path

from coupling.config import dumps_toml
from coupling.participant import PARTNER_FAILED
from coupling.protocol import Message
from coupling.supervisor import Supervisor, free_ports
from coupling.transport import LEASE, Pending, PeerLost, Transport, TransportTimeout

ROOT = Path(__file__).resolve().parents[2]
TOY = ROOT / "tests/coupling/toy_participant.py"


def run_and_signal(tmp_path, target, signum, **transport):
    """Coordinator and toy participants on a long toy scene; ``signum`` goes to ``target``
    once the run is past step 5.  Returns (code, log, sup, summary, seconds after the signal)."""
    with open(ROOT / "tests/coupling/scenes/toy_coupled.toml", "rb") as f:
        d = tomllib.load(f)
    d["scene"]["end_time"] = 100.0
    d["transport"] = transport
    scene = tmp_path / "scene.toml"
    scene.write_text(dumps_toml(d))
    names = ("coordinator", "fluid", "structure")
    common = [str(scene), "--run-id", f"dead-{os.getpid()}-{time.time_ns()}"]
    for n, port in zip(names, free_ports(len(names))):
        common += ["--endpoint", f"{n}=tcp/127.0.0.1:{port}"]
    env = {"PYTHONPATH": str(ROOT)}
    sup = Supervisor(stream=io.StringIO(), grace=1.0)
    sup.start("coordinator", [sys.executable, "-m", "coupling.coordinator"] + common
              + ["--out", str(tmp_path / "out")], env)
    for n in names[1:]:
        sup.start(n, [sys.executable, str(TOY), n] + common, env)
    sent = []

    def signal_when_stepping():
        t_end = time.monotonic() + 60
        while sup.progress.get("step", 0) < 5 and time.monotonic() < t_end:
            time.sleep(0.05)
        sent.append(time.monotonic())
        os.kill(sup.procs[target].popen.pid, signum)
    threading.Thread(target=signal_when_stepping, daemon=True).start()
    code = sup.wait()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    return code, sup.stream.getvalue(), sup, summary, time.monotonic() - sent[0]


def test_killed_participant_disappeared_it_did_not_time_out(tmp_path):
    """Was: "did not answer 'phase' structure_6 within 120 s (it is alive ...)" < 1 s after
    the kill (the reply stream ends at once, and the liveliness token was not gone yet)."""
    code, log, sup, s, seconds = run_and_signal(tmp_path, "structure", signal.SIGKILL)
    assert code == 1 and seconds < 10.0, log
    assert sup.failure == "process 'structure' was killed by signal 9", log
    assert s["status"] == "error"
    assert s["reason"].startswith("process 'structure' disappeared during 'phase' "), s["reason"]
    assert f"of step {s['steps'] + 1}: its Zenoh session closed within " in s["reason"], \
        s["reason"]
    assert "limit" not in s["reason"] and "alive" not in s["reason"]
    assert f"'coordinator' exited with code {PARTNER_FAILED}" in log, log


def test_stopped_participant_is_named_as_hung_not_the_coordinator(tmp_path):
    """SIGSTOP: the fluid does not answer within transport.step_timeout; the coordinator
    names it (BLAME) and the launcher blames it as hung (it blamed the coordinator)."""
    code, log, sup, s, seconds = run_and_signal(tmp_path, "fluid", signal.SIGSTOP,
                                                step_timeout=2.0)
    assert code == 1 and seconds < 15.0, log
    assert sup.failure.startswith("process 'fluid' did not answer 'phase' "), log
    assert "within the 2 s limit (transport.step_timeout; waited 2." in sup.failure, log
    assert sup.failure.endswith("; it is still running (hung): stopped"), log
    assert "BLAME" not in log
    assert f"also: 'coordinator' exited with code {PARTNER_FAILED}" in log, log
    assert s["reason"].startswith("process 'fluid' did not answer 'phase' "), s["reason"]


def _no_reply(waited, timeout=120.0, step=7):
    """What ``collect`` raises for a request whose reply stream ended, empty, ``waited`` s
    after it was sent."""
    msg = Message(type="phase", src="coordinator", step=step, t=0.0, body={"phase": "structure_6"})
    pending = Pending(target="structure", key="k", msg=msg, timeout=timeout, replies=[],
                      t0=time.monotonic() - waited)
    try:
        Transport(name="coordinator", run_id="r", endpoints=None).collect(pending)
    except (PeerLost, TransportTimeout) as e:
        assert e.who == "structure"
        return e
    raise AssertionError("no exception")


def test_an_empty_reply_stream_says_which_limit_ran_out():
    """The SIGSTOP case with the default step_timeout: Zenoh drops a peer silent for its lease
    (10 s), which ends the reply stream long before the step's 120 s."""
    gone = _no_reply(0.02)
    assert isinstance(gone, PeerLost) and "disappeared during 'phase' structure_6 of step 7: " \
        "its Zenoh session closed within 0.02 s of the request, without a reply" in str(gone)
    silent = _no_reply(LEASE + 0.01)
    assert isinstance(silent, PeerLost) and str(silent) == (
        "process 'structure' did not answer 'phase' structure_6 of step 7 for 10.0 s: its Zenoh "
        "session closed without a reply (the process exited, or was silent for the Zenoh "
        "lease, 10 s; the reply's limit is 120 s)")
    late = _no_reply(900.0, timeout=900.0, step=2)
    assert isinstance(late, TransportTimeout) and "within the 900 s limit " \
        "(transport.first_steps_timeout; waited 900.0 s)" in str(late)
