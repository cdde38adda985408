"""Run output: one HDF5 file, a VTKHDF file per solver for ParaView (optionally XDMF indexes
into them), ``monitors.csv`` and ``summary.json``.

HDF5 layout (``results.h5``)::

    /                      attrs: scene, run_id, dimension, config (resolved TOML text)
    /fluid/frames/NNNNNN   groups with x, v, p, rho, vol, kind  (attrs: time, step)
    /structure/frames/NNNNNN   nodes (current coords), displacement, velocity,
                           element_strain, elements (connectivity)  (attrs: time, step)
    /monitors/time, /monitors/step, /monitors/<name>   time series (1D, growing)
    /trace                 phase trace: step, phase, process, start, end (wall seconds)
    /structure/events      fractures and first hinges: kind, time, step, element, member, end
    / attrs restarts       a restarted run: JSON list of its restarts (step, time, checkpoint)

A restart (``resume_step``) opens the file of the stopped run and truncates it to the
checkpoint's step first: frames, monitor rows (also in ``monitors.csv``) and trace rows of
later steps are dropped, the VTKHDF files are written anew from the frames kept.

Every dataset carries a ``units`` attribute (``FIELD_UNITS``, ``MONITOR_UNITS``); one unit per
column, comma separated, where the columns differ ("m, m, m, rad, rad, rad").

Every write is followed by ``flush()``, so a run that stops early leaves a readable file.
Monitor rows are buffered and written in blocks (every ``MONITOR_BLOCK`` rows, every
``MONITOR_FLUSH_SECONDS`` of wall time, before every frame and trace write, and on close): a
row written and flushed per step cost 1.5-2 ms of h5py calls, which the coordinator spent
between the phases of every step (it was counted as coupling exchange).  A coordinator killed
by SIGKILL loses at most the last second of monitor rows in ``results.h5``; every other stop
flushes them.  ``monitors.csv`` gets every row at once (a line write and flush, microseconds),
so it can be followed while the run writes.
"""
from __future__ import annotations

import json
import os
import time

import h5py
import numpy as np

from .vtkhdf import VtkHdfSeries, fluid_frame, structure_frame, write_xdmf

_STR = h5py.string_dtype()
#: monitor rows are written to the file in blocks of at most this many rows ...
MONITOR_BLOCK = 500
#: ... and at least this often [s of wall time]
MONITOR_FLUSH_SECONDS = 1.0

_DOF6 = "m, m, m, rad, rad, rad"
#: unit of every frame dataset, by solver and name ("{vol}": m^3 in 3D, m^2 in 2D)
FIELD_UNITS = {
    "fluid": {"x": "m", "v": "m/s", "p": "Pa", "rho": "kg/m^3", "vol": "{vol}", "kind": "1",
              "id": "1"},
    "structure": {"nodes": "m", "displacement": _DOF6,
                  "velocity": "m/s, m/s, m/s, rad/s, rad/s, rad/s",
                  "elements": "1", "element_strain": "1", "element_hinge": "1",
                  "element_integration_point": "1", "element_fractured": "1",
                  # asi_gauss: (N, Qy, Qz, Mx, My, Mz), local axes
                  "element_section_forces": "N, N, N, N m, N m, N m",
                  "element_end_yield_function": "1", "element_fibre_strain": "1",
                  # opensees: N, Mz_A, Mz_B, My_A, My_B, T
                  "element_basic_force": "N, N m, N m, N m, N m, N m"},
}
#: unit of each monitor kind (coupling.config.MONITOR_KINDS) as (3D, 2D): a 2D fluid is a
#: slice one metre deep, so its energies and mass are per metre of depth; the beam is the
#: declared 3D section in both (1 m deep in a coupled 2D scene); "{dof}": m or rad by the dof
MONITOR_UNITS = {
    "kinetic_energy": ("J", "J/m"), "potential_energy": ("J", "J/m"),
    "mechanical_energy": ("J", "J/m"), "max_speed": ("m/s", "m/s"),
    "max_pressure": ("Pa", "Pa"),
    "surge_front": ("m", "m"), "pressure_probe": ("Pa", "Pa"),
    "particles_outside": ("1", "1"), "wall_clamps": ("1", "1"), "mass": ("kg", "kg/m"),
    "solid_volume": ("m3", "m2"),
    "fluid_inside_members": ("1", "1"), "member_penetration": ("dx", "dx"),
    "node_displacement": ("{dof}", "{dof}"), "node_velocity": ("{dof}/s", "{dof}/s"),
    "strain_energy": ("J", "J"), "support_reaction": ("{force}", "{force}"),
    "base_shear": ("N", "N"), "fluid_force": ("N", "N"), "contact_force": ("N", "N"),
    "body_position": ("m", "m"), "body_velocity": ("m/s", "m/s"),
}
TRACE_UNITS = {"step": "1", "phase": "", "process": "", "start": "s", "end": "s"}


def monitor_unit(kind: str, dimension: int, dof: str | None = None) -> str:
    """The unit of a monitor of ``kind`` (``MONITOR_UNITS``)."""
    unit = MONITOR_UNITS[kind][0 if dimension == 3 else 1]
    rot = (dof or "").startswith("r")
    return unit.replace("{dof}", "rad" if rot else "m").replace("{force}", "N m" if rot else "N")


def field_unit(source: str, name: str, dimension: int) -> str:
    """The unit of frame dataset ``name`` of ``source``; "unknown" for a field not in
    ``FIELD_UNITS`` (a plug-in solver's extra state fields)."""
    unit = FIELD_UNITS.get(source, {}).get(name, "unknown")
    return unit.replace("{vol}", "m^3" if dimension == 3 else "m^2")


class MonitorCsv:
    """``monitors.csv``: header ``step,time [s],<name> [<unit>],...``, then one line per monitor
    row (repr of each value, ``nan`` where a monitor was not evaluated), flushed per line."""

    def __init__(self, path: str, units: dict[str, str], resume_step: int | None = None):
        head = ",".join(["step", "time [s]"] + [f"{n} [{u}]" for n, u in units.items()]) + "\n"
        if resume_step is not None and os.path.isfile(path):
            # a restart: keep the rows up to the checkpoint, drop the killed run's later ones
            with open(path) as fh:
                lines = fh.readlines()
            if not lines or lines[0] != head:
                raise ValueError(f"{path}: its header is not that of this scene's monitors")
            keep = [ln for ln in lines[1:] if ln.endswith("\n")
                    and int(ln.split(",", 1)[0]) <= resume_step]
            self.fh = open(path, "w")
            self.fh.write(head + "".join(keep))
        else:
            self.fh = open(path, "w")
            self.fh.write(head)
        self.fh.flush()

    def write(self, step: int, t: float, values: list[float]):
        self.fh.write(",".join([str(int(step)), repr(float(t))]
                               + [repr(float(v)) for v in values]) + "\n")
        self.fh.flush()

    def close(self):
        if not self.fh.closed:
            self.fh.close()


class RunOutput:
    """``results.h5``, ``results_<solver>.vtkhdf`` (and ``.xdmf`` with ``xdmf``) and
    ``monitors.csv`` of one run; ``monitors`` maps each monitor name to its unit."""

    def __init__(self, *, path: str, scene_name: str, run_id: str, dimension: int,
                 config_text: str, monitors: dict[str, str], xdmf: bool,
                 resume_step: int | None = None):
        self.path = path
        self.dimension = dimension
        self.n_frames = {"fluid": 0, "structure": 0}
        self.vtk: dict[str, VtkHdfSeries] = {}
        self.xdmf = xdmf
        self.last_monitors: dict[str, float] = {}
        self._rows: list[tuple] = []          # buffered monitor rows (t, step, values)
        self._rows_written = time.monotonic()
        self._monitor_names = list(monitors)
        if resume_step is not None:
            self._resume(resume_step, scene_name, run_id, config_text, monitors)
            return
        self.f = h5py.File(path, "w")
        self.f.attrs.update(scene=scene_name, run_id=run_id, dimension=dimension,
                            config=config_text)
        g = self.f.create_group("monitors")
        for name, unit in [("time", "s"), ("step", "1")] + list(monitors.items()):
            g.create_dataset(name, shape=(0,), maxshape=(None,),
                             dtype="i8" if name == "step" else "f8", chunks=(1024,))
            g[name].attrs["units"] = unit
        self.csv = MonitorCsv(os.path.join(os.path.dirname(os.path.abspath(path)),
                                           "monitors.csv"), monitors)
        tr = self.f.create_group("trace")
        for name, dt in (("step", "i8"), ("phase", _STR), ("process", _STR), ("start", "f8"),
                         ("end", "f8")):
            tr.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dt, chunks=(4096,))
            tr[name].attrs["units"] = TRACE_UNITS[name]
        self.f.flush()

    def _resume(self, step, scene_name, run_id, config_text, monitors):
        """A restart from the checkpoint of ``step``: open the run's file and drop what the
        stopped run wrote after that step (frames, monitor rows, trace rows; the VTKHDF
        files are written anew from the frames kept), so that nothing is written twice."""
        self.f = h5py.File(self.path, "a")
        have = self.f.attrs.get("scene")
        if have != scene_name or list(self.f["monitors"]) != sorted(
                ["time", "step"] + list(monitors)):
            raise ValueError(f"{self.path}: holds scene {have!r} with monitors "
                             f"{sorted(self.f['monitors'])}, not this scene's")
        self.f.attrs.update(run_id=run_id, config=config_text)
        for source in self.n_frames:
            frames = self.f.get(f"{source}/frames")
            if frames is None:
                continue
            for name in sorted(frames):
                if int(frames[name].attrs["step"]) > step:
                    del frames[name]
            self.n_frames[source] = len(frames)
        for group in ("monitors", "trace", "structure/events"):
            g = self.f.get(group)
            if g is None:
                continue
            keep = int(np.searchsorted(g["step"][:], step, side="right"))
            for ds in g.values():
                ds.resize((keep,))
        self.f.flush()
        for source in self.n_frames:        # the ParaView series: written anew, frames kept
            base = os.path.splitext(self.path)[0]
            for ext in (".vtkhdf", ".xdmf"):
                if os.path.exists(f"{base}_{source}{ext}"):
                    os.remove(f"{base}_{source}{ext}")
            frames = self.f.get(f"{source}/frames")
            for name in sorted(frames) if frames is not None else ():
                grp = frames[name]
                fields = {k: grp[k][()] for k in grp}
                units = {k: grp[k].attrs.get("units", "unknown") for k in grp}
                self._write_vtk(source, float(grp.attrs["time"]), fields, units)
        self.csv = MonitorCsv(os.path.join(os.path.dirname(os.path.abspath(self.path)),
                                           "monitors.csv"), monitors, resume_step=step)

    def record_restart(self, restarts: list[dict]):
        """The restarts of this run so far, as JSON in the root attribute ``restarts``."""
        self.f.attrs["restarts"] = json.dumps(restarts)
        self.f.flush()

    @staticmethod
    def _append(ds, values):
        n = ds.shape[0]
        ds.resize((n + len(values),))
        ds[n:] = values

    def write_monitors(self, step: int, t: float, values: dict[str, float]):
        """Write one monitor row to ``monitors.csv`` and buffer it for ``results.h5`` (NaN for
        monitors not evaluated at this step)."""
        row = [values.get(name, np.nan) for name in self._monitor_names]
        self.csv.write(step, t, row)
        self._rows.append((t, step, row))
        for name in self._monitor_names:
            if name in values:
                self.last_monitors[name] = float(values[name])
        if (len(self._rows) >= MONITOR_BLOCK
                or time.monotonic() - self._rows_written > MONITOR_FLUSH_SECONDS):
            self.flush_monitors()

    def flush_monitors(self):
        """Write the buffered monitor rows (one resize per dataset) and flush the file."""
        self._rows_written = time.monotonic()
        if not self._rows:
            return
        rows, self._rows = self._rows, []
        g = self.f["monitors"]
        self._append(g["time"], [r[0] for r in rows])
        self._append(g["step"], [r[1] for r in rows])
        for k, name in enumerate(self._monitor_names):
            self._append(g[name], [r[2][k] for r in rows])
        self.f.flush()

    def write_events(self, events):
        """Append structure events (fracture / first hinge dicts) to ``/structure/events``."""
        g = self.f.require_group("structure/events")
        for name, dt, unit in (("kind", _STR, "1"), ("time", "f8", "s"), ("step", "i8", "1"),
                               ("element", "i8", "1"), ("member", "i8", "1"),
                               ("end", _STR, "1")):
            if name not in g:
                g.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dt, chunks=(64,))
                g[name].attrs["units"] = unit
            self._append(g[name], [e[name] for e in events])
        self.f.flush()

    def write_trace(self, rows):
        self.flush_monitors()
        if not rows:
            return
        tr = self.f["trace"]
        steps, phases, procs, starts, ends = zip(*rows)
        self._append(tr["step"], steps)
        self._append(tr["phase"], phases)
        self._append(tr["process"], procs)
        self._append(tr["start"], starts)
        self._append(tr["end"], ends)
        self.f.flush()

    def write_frame(self, source: str, step: int, t: float, fields: dict):
        """One frame of ``source`` (fluid / structure) to ``results.h5`` and its VTKHDF file."""
        self.flush_monitors()
        grp = self.f.require_group(f"{source}/frames").create_group(f"{self.n_frames[source]:06d}")
        self.n_frames[source] += 1
        grp.attrs.update(time=t, step=step)
        units = {}
        for k, v in fields.items():
            arr = np.asarray(v)
            if arr.dtype == bool:  # HDF5 stores bool as an enum that XDMF readers reject
                arr = arr.astype(np.int8)
            units[k] = field_unit(source, k, self.dimension)
            grp.create_dataset(k, data=arr).attrs["units"] = units[k]
        self.f.flush()
        self._write_vtk(source, t, fields, units)

    def _write_vtk(self, source, t, fields, units):
        make, geometry = {"fluid": (fluid_frame, "x"),
                          "structure": (structure_frame, "nodes")}.get(source, (None, None))
        if make is None or geometry not in fields:
            return
        base = os.path.splitext(self.path)[0]
        if source not in self.vtk:
            self.vtk[source] = VtkHdfSeries(f"{base}_{source}.vtkhdf")
        series = self.vtk[source]
        series.write(make(fields, t, units))
        if self.xdmf:
            write_xdmf(series, f"{base}_{source}.xdmf", source)

    def close(self):
        if self.f:
            self.flush_monitors()
            self.f.flush()
            self.f.close()
            self.f = None
        for series in self.vtk.values():
            series.close()
        self.csv.close()


def write_summary(path: str, summary: dict):
    from .provenance import collect   # versions, git commit, threads, cores (summary.json)

    summary = {**summary, "provenance": collect(os.path.dirname(path) or ".")}
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(summary, fh, indent=2, default=float)
    os.replace(tmp, path)
