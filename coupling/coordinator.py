"""The coordinator process: handshake, then the PMS phase sequence of every step.

    python -m coupling.coordinator scene.toml --run-id ID --out DIR [--endpoint NAME=EP ...]

Per step n of a coupled scene (METHOD.md section 3) two control round trips:

``fluid_apply_1_5`` (fluid)  apply the structure's motion of step n-1 (eqs 28, 35-39), then
                             PMS steps 1-5 of step n, publish the element loads;
                             ``fluid_1_5`` when there is no motion left to apply (step 1,
                             and the step after an explicit ``fluid_apply``)
``structure_6`` (structure)  step 6: receive the loads, advance, publish the motion

and, on the steps that write output (and the last step), a third one, ``fluid_apply``
(fluid: apply the motion of step n now), so that the fields written are those of the end
of step n.  The physics order is the six-step order with the apply of step n before the
fluid steps 1-4 of step n+1, exactly as with one phase per step; only the round trip that
used to carry it is merged into the next one.  A scene with one solver runs only that
solver's phase.

Every phase is a query whose reply is its acknowledgement.  A process gets one request at a
time, in PMS order, and its phases are recorded in the trace (step, phase, process, wall
start, wall end).  Requests to the two solvers overlap (``Coordinator.run_step``): each
phase waits for the partner data of the step it needs, so the work stays in the six-step
order while the messages between steps are not on the critical path.  A process waiting for
data when a new request (a stop) arrives gives up the phase (``transport.Superseded``).

The fluid's monitors belong to the state after the apply of their step, so a step's monitor
row is written when the phase that applied its motion has answered (one step later when the
apply is merged into the next fluid phase).
"""
from __future__ import annotations

import json
import os
import sys
import time
from collections import defaultdict
from dataclasses import dataclass

from . import checkpoint as ckpt
from . import faults
from .config import Scene, dumps_toml, resolved_dict
from .output import RunOutput, monitor_unit, write_summary
from .participant import PARTNER_FAILED, install_sigterm
from .protocol import Message, ProtocolError
from .transport import Pending, PeerLost, RemoteError, Transport, TransportTimeout


COUPLED = ("fluid", "structure")


def phase_plan(participants: tuple[str, ...], *, motion_pending: bool = False,
               apply_now: bool = True) -> list[tuple[str, str, int]]:
    """(process, phase, monitor step offset) triples of one step, in PMS order.

    ``motion_pending``: the structure's motion of the previous step is not yet applied on the
    fluid side; ``apply_now``: apply this step's motion before the step ends (output steps).
    The offset says which step's monitors the phase evaluates: 0 this step, -1 the previous
    one, ``None`` none."""
    if participants == COUPLED:
        first = ("fluid", "fluid_apply_1_5", -1) if motion_pending else ("fluid", "fluid_1_5", None)
        plan = [first, ("structure", "structure_6", 0)]
        if apply_now:
            plan.append(("fluid", "fluid_apply", 0))
        return plan
    if participants == ("fluid",):
        return [("fluid", "fluid_1_4", 0)]
    if participants == ("structure",):
        return [("structure", "structure_6", 0)]
    raise ValueError(f"no phase plan for participants {participants}")


@dataclass
class _Job:
    """A phase request in flight."""
    proc: str
    phase: str
    step: int
    pending: Pending
    w0: float


class Coordinator:
    def __init__(self, *, scene: Scene, run_id: str, transport: Transport, output: RunOutput,
                 run_dir: str | None = None, restart: ckpt.Checkpoint | None = None,
                 launch: dict | None = None, fault=None):
        self.scene = scene
        #: the test hook of coupling/faults.py (off by default)
        self.fault = fault if fault is not None else faults.from_env("coordinator")
        #: what the coordinator is doing, for the message of an error of its own
        self.doing = 'starting'
        self.run_dir = run_dir
        self.restart = restart
        self.launch = launch or {}
        self.step0 = restart.step if restart is not None else 0   # the step the run starts from
        self.code = ckpt.code_version() if scene.output.checkpoints else None
        self.checkpoints_written: list[int] = []
        self.checkpoint_seconds = 0.0
        self.last_checkpoint_wall = time.perf_counter()
        self.restarts = list(restart.record.get("restarts", [])) if restart is not None else []
        self.run_id = run_id
        self.tr = transport
        self.out = output
        self.parts = scene.participants
        phase_plan(self.parts)  # fails early for an unknown combination
        self.motion_pending = False   # fluid has not applied the structure's last motion
        self.ahead = None             # the fluid's request of the next step, sent ahead
        self.open_row = None          # (step, t, values): monitors waiting for the fluid's
        self.trace: list[tuple] = []
        self.phase_count: dict[str, int] = defaultdict(int)     # phases run, for summary
        self.t_start = time.perf_counter()
        self.phase_time = defaultdict(float)
        self.process_time = defaultdict(float)
        self.meta: dict = {}
        self.setup_reports: dict = {}
        self.reports: dict = {}
        # fractures and first hinges (structure_6 replies); a restart keeps those up to its step
        self.events: list[dict] = (list(restart.record.get("events", [])) if restart is not None
                                   else [])
        self.step = self.step0
        self.last_progress = 0.0
        # where the step time goes (summary["coupling"]): the wall window of the measured
        # steps, each participant's phase walls and their breakdown ("timing" in the replies)
        self.window: list[float] | None = None   # [first request sent, last step done]
        self.output_seconds = 0.0
        self.busy = defaultdict(lambda: defaultdict(float))   # process -> part -> seconds
        self.round_trips = 0
        self.round_trip_time = defaultdict(float)  # phase wall less the participant's work
        self.latency = defaultdict(float)

    def _msg(self, type_, step, t, body=None):
        return Message(type=type_, src="coordinator", step=step, t=t, body=body or {})

    def _request(self, proc, msg, timeout, expect="ack"):
        self.tr.raise_if_lost(self.parts)
        return self.tr.request(proc, msg, timeout=timeout, expect=expect)

    # -- handshake ----------------------------------------------------------------------
    def handshake(self):
        tp = self.scene.transport
        self.tr.wait_alive(self.parts, tp.handshake_timeout,
                           check=lambda: self.tr.raise_if_lost(self.parts))
        self.doing = "sending 'hello' of step 0"
        self.fault.at("hello", 0)
        for p in self.parts:
            self.meta[p] = self._request(p, self._msg("hello", 0, 0.0), tp.handshake_timeout,
                                         expect="meta").body
            dim = self.meta[p].get("dimension")
            if dim != self.scene.dimension:
                raise ProtocolError(f"process {p!r} reports dimension {dim}, "
                                    f"scene.dimension is {self.scene.dimension}")
        # Static metadata goes once: the fluid learns the member particles of the structure.
        partner = {"fluid": "structure", "structure": "fluid"}
        self.doing = "sending 'setup' of step 0"
        self.fault.at("setup", 0)
        for p in self.parts:
            other = partner[p]
            body = self.meta[other].get("static", {}) if other in self.meta else {}
            self.setup_reports[p] = self._request(p, self._msg("setup", 0, 0.0, body),
                                                  tp.handshake_timeout).body

    # -- time loop ----------------------------------------------------------------------
    def _due_monitors(self, step):
        due = defaultdict(list)
        for m in self.scene.output.monitors:
            if step % m.every == 0:
                due[m.source].append(m.name)
        return due

    def _output_due(self, step):
        iv = max(1, int(round(self.scene.output.interval / self.scene.scene.dt)))
        return step % iv == 0 or step == self.scene.n_steps

    def _checkpoint_due(self, step):
        """A checkpoint at the end of ``step``: every ``output.checkpoint_interval`` of
        simulated time, or once ``checkpoint_wall_minutes`` of wall time passed since the last
        (decided as the step starts); never at the last step, which ends the run."""
        o = self.scene.output
        if not o.checkpoints or step >= self.scene.n_steps:
            return False
        if o.checkpoint_interval is not None:
            every = max(1, int(round(o.checkpoint_interval / self.scene.scene.dt)))
            if step % every == 0:
                return True
        return (o.checkpoint_wall_minutes is not None and time.perf_counter()
                - self.last_checkpoint_wall >= 60.0 * o.checkpoint_wall_minutes)

    def _timeout(self, step):
        """The phase timeout of ``step``: the first steps of a run, restarted or not, may
        compile the numba kernels (``TransportParams.phase_timeout``)."""
        return self.scene.transport.phase_timeout(step - self.step0)

    def record(self, step, t) -> dict:
        """The coordinator's part of a checkpoint (coupling/checkpoint.py): what the scene,
        code and launch were, and how far the output got.  The loop itself needs only the
        step: a checkpoint step applies its motion (no motion pending, no request sent ahead,
        its monitor row written)."""
        return {"time": t, "run_id": self.run_id, "scene_name": self.scene.scene.name,
                "scene": resolved_dict(self.scene),
                "scene_hash": ckpt.scene_hash(resolved_dict(self.scene)),
                "code": self.code, "launch": self.launch,
                "numba_threads": _numba_threads(), "frames": dict(self.out.n_frames),
                "last_monitors": dict(self.out.last_monitors), "reports": self.reports,
                "restarts": self.restarts, "events": self.events}

    def write_checkpoint(self, step, t):
        """Ask every process for its state (phase ``checkpoint``) and write them with the
        coordinator's record, atomically (``checkpoint.write_checkpoint``)."""
        w0 = time.perf_counter()
        self.doing = f"asking for the checkpoint states of step {step}"
        msg = self._msg("phase", step, t, {"phase": "checkpoint"})
        sent = [(p, self.tr.send(p, msg, timeout=self._timeout(step))) for p in self.parts]
        states = {p: self.tr.collect(pending, expect="ack").body["state"] for p, pending in sent}
        self.doing = f"writing the checkpoint of step {step}"
        self.out.flush_monitors()
        self._flush_trace()
        ckpt.write_checkpoint(self.run_dir, step, self.record(step, t), states,
                              self.scene.output.checkpoint_keep,
                              during=lambda: self.fault.at("checkpoint", step))
        self.checkpoints_written.append(step)
        self.last_checkpoint_wall = time.perf_counter()
        self.checkpoint_seconds += self.last_checkpoint_wall - w0

    def restore(self):
        """A restart: hand every process its state of the checkpoint (after setup)."""
        ck = self.restart
        for p in self.parts:
            self._request(p, Message(type="restore", src="coordinator", step=ck.step,
                                     t=ck.time, body={"state": ck.state(p)}),
                          self.scene.transport.handshake_timeout)
        self.reports = dict(ck.record.get("reports", {}))

    def write_output(self, step, t):
        if not self.scene.output.fields:
            return
        self.doing = f"writing the output of step {step}"
        msg = self._msg("phase", step, t, {"phase": "output"})
        sent = [(p, self.tr.send(p, msg, timeout=self._timeout(step))) for p in self.parts]
        for i, (p, pending) in enumerate(sent):
            self.out.write_frame(p, step, t, self.tr.collect(pending, expect="ack").body
                                 .get("fields", {}))
            if i == 0:   # the hook's fault in the middle of the frame writes
                self.fault.at("output", step)
        self._flush_trace()

    def _dispatch(self, proc, phase, step, names):
        """Send one phase request; ``_collect`` takes its acknowledgement."""
        w0 = time.perf_counter()
        self.doing = f"sending 'phase' {phase} of step {step}"
        self.fault.at(phase, step)
        pending = self.tr.send(proc, self._msg("phase", step, step * self.scene.scene.dt,
                                               {"phase": phase, "monitors": names}),
                               timeout=self._timeout(step))
        return _Job(proc=proc, phase=phase, step=step, pending=pending, w0=w0)

    def _collect(self, job, which, values):
        self.doing = f"waiting for 'phase' {job.phase} of step {job.step}"
        rep = self.tr.collect(job.pending, expect="ack")
        w1 = time.perf_counter()
        self.phase_count[job.phase] += 1
        self.trace.append((job.step, job.phase, job.proc, job.w0 - self.t_start,
                           w1 - self.t_start))
        self.phase_time[job.phase] += w1 - job.w0
        self.process_time[job.proc] += rep.body.get("wall", w1 - job.w0)
        got = rep.body.get("monitors", {})
        if got:
            if which is None:
                raise ProtocolError(f"process {job.proc!r} sent monitors in phase {job.phase!r}, "
                                    f"which evaluates none")
            values[which].update(got)
        if rep.body.get("report"):
            self.reports[job.phase] = rep.body["report"]
        if rep.body.get("events"):
            self.events.extend(rep.body["events"])
            self.out.write_events(rep.body["events"])
        # the first step carries one-time costs (JIT)
        if job.step > self.step0 + 1 or self.scene.n_steps == self.step0 + 1:
            if self.window is None:
                self.window = [job.w0, w1]
            self._account(job.proc, rep.body)
            self.round_trip_time[job.phase] += (w1 - job.w0) - rep.body.get("wall", 0.0)
            if "t_start" in rep.body:  # same host: request and reply latency apart
                self.latency["request"] += rep.body["t_start"] - job.w0
                self.latency["reply"] += w1 - rep.body["t_end"]

    def run_step(self, step):
        """One step of the phase plan.

        Coupled scenes overlap the *requests*: the structure's request of step n goes out
        with the fluid's, and the fluid's request of step n+1 as soon as the fluid has
        answered step n.  (The work overlaps only where the data allow: the fluid publishes
        the loads before its shifting and checks, which the structure's step 6 then
        overlaps.)  Each phase then starts by waiting for its partner's data
        of the step it needs (loads of step n: PMS step 5 -> 6; motion of step n: step 6 ->
        the fluid's apply), which the messages' step numbers make exact.  So the six-step order
        is kept while the critical path per step carries two data messages and no control
        round trip (each hop costs a chain of thread wake-ups, about 0.5-1 ms on this kind of
        machine; four hops per step were 22 % of a 2D coupled step)."""
        t = step * self.scene.scene.dt
        output_now = self._output_due(step)
        checkpoint_now = self._checkpoint_due(step)
        # a checkpoint is taken with the motion applied: the phases differ, the physics not
        apply_now = output_now or checkpoint_now
        plan = phase_plan(self.parts, motion_pending=self.motion_pending, apply_now=apply_now)
        due = {0: self._due_monitors(step)}
        if self.open_row is not None:
            due[-1] = self._due_monitors(self.open_row[0])
        values = {0: {}, -1: self.open_row[2] if self.open_row is not None else {}}

        def names(proc, which):
            return due[which][proc] if which is not None else []

        if self.parts == COUPLED:
            (fproc, fphase, fwhich), (sproc, sphase, swhich) = plan[:2]
            job_f = self.ahead
            self.ahead = None
            if job_f is None:
                job_f = self._dispatch(fproc, fphase, step, names(fproc, fwhich))
            elif (job_f.phase, job_f.step) != (fphase, step):
                raise ProtocolError(f"coordinator: {job_f.phase} of step {job_f.step} was sent "
                                    f"ahead, but step {step} starts with {fphase}")
            job_s = self._dispatch(sproc, sphase, step, names(sproc, swhich))
            self._collect(job_f, fwhich, values)
            if not apply_now:  # the last step always applies (apply_now), so step + 1 exists
                self.ahead = self._dispatch("fluid", "fluid_apply_1_5", step + 1,
                                            self._due_monitors(step)["fluid"])
            self._collect(job_s, swhich, values)
            rest = plan[2:]
        else:
            rest = plan
        for proc, phase, which in rest:
            self._collect(self._dispatch(proc, phase, step, names(proc, which)), which, values)
        self.flush_monitors()  # the previous step's row is complete now
        self.motion_pending = self.parts == COUPLED and not apply_now
        self.open_row = (step, t, values[0])
        if not self.motion_pending:
            self.flush_monitors()
        if apply_now:
            w0 = time.perf_counter()
            if output_now:
                self.write_output(step, t)
            if checkpoint_now:
                self.write_checkpoint(step, t)
            if self.window is not None:
                self.output_seconds += time.perf_counter() - w0
        if self.window is not None:
            self.window[1] = time.perf_counter()
        self.step = step

    def flush_monitors(self):
        """Write the open monitor row (also on failure: then the fluid's values may miss)."""
        if self.open_row is not None:
            step, t, values = self.open_row
            self.open_row = None
            if values:
                self.out.write_monitors(step, t, values)

    def _account(self, proc, body):
        self.round_trips += 1
        part = self.busy[proc]
        part["busy"] += body.get("wall", 0.0)
        for k, v in body.get("timing", {}).items():
            part[k] += v

    def coupling_summary(self) -> dict:
        """Where the step time goes (issue 5), over the steps after step 1 (which carries
        one-time costs: numba functions loaded or compiled, first neighbour lists).

        ``step_seconds`` is the wall from the first measured request to the end of the last
        step.  Each process is, at any moment of it, either in a phase (``busy``: its solver
        step, the mapping and volume correction, and ``exchange``, the publish and receive of
        the data messages, which includes waiting for the partner's data), writing output,
        or ``idle``: waiting for the coordinator's next request.  The requests overlap
        (run_step), so the two processes' busy times overlap too and cannot be added up.

        The coupling's cost is read off the critical process, the one with the most work of
        its own, busy less exchange (the fluid, in practice): without any coupling cost that
        process would only compute.  So ``share`` = (control + data + mapping + volume
        correction) / step, all of the critical process, where control is its idle time
        (control round trips, scheduling, the coordinator's bookkeeping) and data its exchange
        time.  ``processes`` gives every process's own breakdown."""
        step = self.window[1] - self.window[0] if self.window is not None else 0.0
        procs = {}
        for p, part in self.busy.items():
            solver = part.get("fluid_step", 0.0) + part.get("structure_step", 0.0)
            named = (solver + part.get("exchange", 0.0) + part.get("mapping", 0.0)
                     + part.get("volume_correction", 0.0))
            procs[p] = {"busy_seconds": part["busy"],
                        "idle_seconds": step - self.output_seconds - part["busy"],
                        "solver_seconds": solver,
                        "exchange_seconds": part.get("exchange", 0.0),
                        "mapping_seconds": part.get("mapping", 0.0),
                        "volume_correction_seconds": part.get("volume_correction", 0.0),
                        "other_seconds": part["busy"] - named}
        # the process with the most work of its own (busy includes waiting for the partner's
        # data: the structure's step 6 waits inside its phase for the fluid's loads)
        crit = max(procs, key=lambda p: procs[p]["busy_seconds"] - procs[p]["exchange_seconds"],
                   default=None)
        c = procs.get(crit, dict.fromkeys(("idle_seconds", "exchange_seconds", "mapping_seconds",
                                           "volume_correction_seconds", "other_seconds"), 0.0))
        coupling = (c["idle_seconds"] + c["exchange_seconds"] + c["mapping_seconds"]
                    + c["volume_correction_seconds"])
        counted = self.step - 1 if self.step > 1 else self.step
        total = {k: sum(q.get(k, 0.0) for q in self.busy.values())
                 for k in ("fluid_step", "structure_step", "contact")}
        return {"steps_measured": counted, "step_seconds": step,
                "critical_process": crit,
                "exchange_seconds": c["idle_seconds"] + c["exchange_seconds"],
                "control_seconds": c["idle_seconds"],
                "data_seconds": c["exchange_seconds"],
                "mapping_seconds": c["mapping_seconds"],
                "volume_correction_seconds": c["volume_correction_seconds"],
                "fluid_step_seconds": total["fluid_step"],
                "structure_step_seconds": total["structure_step"],
                "contact_seconds": total["contact"],          # of the structure step
                "other_seconds": c["other_seconds"],
                "output_seconds": self.output_seconds,
                "processes": procs,
                "control_round_trips": self.round_trips,
                "round_trip_seconds": dict(self.round_trip_time),
                "latency_seconds": dict(self.latency),  # meaningful on one host only
                "share": coupling / step if step > 0 else 0.0}

    def progress(self, force=False):
        now = time.perf_counter()
        if not force and now - self.last_progress < 0.25:
            return
        self.last_progress = now
        print("PROGRESS " + json.dumps({"step": self.step, "steps": self.scene.n_steps,
                                        "t": self.step * self.scene.scene.dt,
                                        "end": self.scene.scene.end_time,
                                        "wall": now - self.t_start}), flush=True)

    def run(self):
        self.handshake()
        if self.restart is not None:
            self.restore()
        else:
            self.write_output(0, 0.0)
        for step in range(self.step0 + 1, self.scene.n_steps + 1):
            self.doing = f"starting step {step}"
            self.fault.at("step", step)
            self.run_step(step)
            self.progress()
        self.progress(force=True)

    def stop_all(self, status: str, reason: str = ""):
        for p in self.parts:
            if not self.tr.alive(p):
                continue
            try:
                self.tr.request(p, self._msg("stop", self.step, self.step * self.scene.scene.dt,
                                             {"status": status, "reason": reason}),
                                timeout=5.0 if status == "ok" else 2.0)
            except Exception as e:  # a partner that is already gone cannot be stopped politely
                print(f"warning: could not stop {p!r} cleanly: {e}", flush=True)

    def _flush_trace(self):
        """Write the trace rows gathered since the last flush and drop them from memory (a
        10^5-step run would otherwise hold 3 x 10^5 rows)."""
        self.out.write_trace(self.trace)
        self.trace.clear()

    def summary(self, status: str, reason: str) -> dict:
        n_phase = self.phase_count
        return {
            "status": status, "reason": reason, "scene": self.scene.scene.name,
            "run_id": self.run_id, "steps": self.step, "steps_planned": self.scene.n_steps,
            "simulated_time": self.step * self.scene.scene.dt,
            "wall_seconds": time.perf_counter() - self.t_start,
            "process_seconds": dict(self.process_time),
            "phase_seconds": {k: {"total": v, "mean": v / max(1, n_phase[k])}
                              for k, v in self.phase_time.items()},
            "monitors": dict(self.out.last_monitors),
            "meta": {p: {k: v for k, v in m.items() if k != "static"} for p, m in self.meta.items()},
            "setup": self.setup_reports,
            "reports": self.reports,
            "events": self.events,
            "coupling": self.coupling_summary(),
            "checkpoints": {"written": self.checkpoints_written,
                            "seconds": self.checkpoint_seconds},
            "restarts": self.restarts,
        }


def _numba_threads():
    from .provenance import numba_threads
    return numba_threads()


def main(argv=None) -> int:
    from .cli import coordinator_args
    args, scene, endpoints, run_id = coordinator_args(argv)
    install_sigterm()
    fault = faults.from_env("coordinator")   # the test hook (coupling/faults.py), off by default
    restart, restart_note = None, None
    if args.restart:
        try:
            restart = ckpt.latest(args.out)
            changed = ckpt.check_restart(restart, scene)
        except ckpt.RestartError as e:
            print(f"ERROR: restart refused: {e}", flush=True)
            return 2
        restart_note = {"step": restart.step, "time": restart.time,
                        "checkpoint": os.path.basename(restart.path), "changed": changed,
                        "run_id": run_id, "date": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        print(f"restart from checkpoint {restart.path} (step {restart.step}, "
              f"t = {restart.time:.6g} s)" + "".join(f"\n  changed: {c}" for c in changed),
              flush=True)
    os.makedirs(args.out, exist_ok=True)
    config_text = dumps_toml(resolved_dict(scene))
    with open(os.path.join(args.out, "config.resolved.toml"), "w") as fh:
        fh.write(config_text)
    output = RunOutput(path=os.path.join(args.out, "results.h5"), scene_name=scene.scene.name,
                       run_id=run_id, dimension=scene.dimension, config_text=config_text,
                       monitors={m.name: monitor_unit(m.kind, scene.dimension, m.dof)
                                 for m in scene.output.monitors},
                       xdmf=scene.output.xdmf,
                       resume_step=restart.step if restart is not None else None)
    if restart is not None:
        output.last_monitors.update(restart.record.get("last_monitors", {}))
    launch = {"scene_path": os.path.abspath(args.scene), "overrides": list(args.set),
              "end_time": args.end_time}
    status, reason, code = "ok", "", 0
    coord = None
    try:
        with Transport(name="coordinator", run_id=run_id, endpoints=endpoints) as tr:
            coord = Coordinator(scene=scene, run_id=run_id, transport=tr, output=output,
                                run_dir=args.out, restart=restart, launch=launch,
                                fault=fault)
            if restart_note is not None:
                coord.restarts.append(restart_note)
                output.record_restart(coord.restarts)
            tr.announce()
            try:
                coord.run()
                coord.stop_all("ok")
            except (PeerLost, RemoteError, TransportTimeout, ProtocolError) as e:
                # a participant that failed (its error reply), disappeared or did not answer
                # is to blame: the BLAME line names it to the launcher, which names it as
                # hung if it is still running (supervisor.Supervisor.wait)
                who = getattr(e, "who", None)
                status, reason, code = "error", str(e), PARTNER_FAILED if who else 1
                n = coord.step + 1   # the coupling step, not a solver's own (sub-)step count
                print(f"ERROR at coupling step {n} (t = {n * scene.scene.dt:.6g} s): {e}",
                      flush=True)
                if who:
                    print(f"BLAME {who} {reason.removeprefix(f'process {who!r} ')}", flush=True)
                coord.stop_all("error", reason)
            except (KeyboardInterrupt, SystemExit) as e:  # SystemExit: SIGTERM (install_sigterm)
                sig = "SIGINT" if isinstance(e, KeyboardInterrupt) else "SIGTERM"
                status, reason, code = "interrupted", f"stopped by a signal ({sig})", 130
                coord.stop_all("error", "interrupted")
            except Exception as e:  # an error of the coordinator's own: stop the others too
                status, reason, code = "error", f"{type(e).__name__}: {e}", 1
                print(f"ERROR: {reason} (the coordinator was {coord.doing})", flush=True)
                coord.stop_all("error", f"the coordinator failed: {reason}")
                raise
    except Exception as e:
        if code == 0:   # not yet said (above)
            status, reason, code = "error", f"{type(e).__name__}: {e}", 1
            print(f"ERROR: {reason}", flush=True)
        raise
    finally:
        if coord is not None:
            coord.flush_monitors()
            coord._flush_trace()
            summary = coord.summary(status, reason)
        else:
            summary = {"status": status, "reason": reason, "steps": 0}
        output.close()
        write_summary(os.path.join(args.out, "summary.json"), summary)
    return code


if __name__ == "__main__":
    sys.exit(main())
