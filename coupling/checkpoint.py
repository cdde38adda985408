"""Checkpoints of a run and the checks of a restart from one.

A checkpoint is a folder ``RUN/checkpoints/NNNNNNNN`` (the coupling step) holding one
``<process>.npz`` per solver process (the dict its adapter's ``state()`` returned) and the
coordinator's ``coordinator.json`` (step, time, the scene and code it belongs to, how it was
launched).  The coordinator writes every file into a hidden temporary folder, fsyncs each
file and the folder, then renames the folder into place (``os.replace``) and fsyncs
``checkpoints/``: a write cut short leaves a temporary folder, never a partial checkpoint,
and the last good one stays.  The last ``output.checkpoint_keep`` are kept.

A state dict holds numpy arrays, Python scalars (float, int, bool, str, None), bytes and
nested dicts.  In the ``.npz`` every array is an entry named by its path (``solver/d``);
the scalars, the bytes' names and the paths of the empty dicts go into one JSON entry,
``__meta__`` (floats by ``repr``, which reads back to the same double).

A restart refuses a folder that is not a run or has no checkpoint, a checkpoint written by
other code (``code_version``: the package version and a hash of the sources) and a scene that
differs from the checkpoint's, naming each key that differs; the keys of ``ALLOWED`` may
differ (a later ``end_time``, other output or checkpoint intervals, the transport).
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
from dataclasses import dataclass

import numpy as np

#: the folder of the checkpoints inside a run folder
FOLDER = "checkpoints"
#: the coordinator's record in a checkpoint
RECORD = "coordinator.json"
#: layout version of a checkpoint
FORMAT = 1
#: scene keys a restart may change (prefixes of dotted key paths); every other change is refused
ALLOWED = ("scene.end_time", "output.interval", "output.checkpoint_interval",
           "output.checkpoint_wall_minutes", "output.checkpoint_keep", "output.xdmf",
           "transport.")
#: the source packages hashed into the code version
PACKAGES = ("coupling", "fluid_solver", "structure_solver")
_SOURCE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class RestartError(ValueError):
    """A restart that is refused; the message says what differs."""


# -- state dicts <-> npz ------------------------------------------------------------------
def _flatten(d: dict, prefix: str, arrays: dict, meta: dict):
    if not d:
        meta["dicts"].append(prefix)
    for k, v in d.items():
        if not isinstance(k, str) or "/" in k:
            raise ValueError(f"checkpoint state: key {k!r} at {prefix or '/'} must be a string "
                             f"without '/'")
        path = f"{prefix}/{k}" if prefix else k
        if isinstance(v, dict):
            _flatten(v, path, arrays, meta)
        elif isinstance(v, np.ndarray):
            if v.dtype.hasobject:
                raise ValueError(f"checkpoint state: {path} is an object array")
            arrays[path] = v
        elif isinstance(v, (bytes, bytearray, memoryview)):
            arrays[path] = np.frombuffer(bytes(v), dtype=np.uint8)
            meta["bytes"].append(path)
        elif isinstance(v, np.generic):
            meta["scalars"][path] = v.item()
        elif v is None or isinstance(v, (bool, int, float, str)):
            meta["scalars"][path] = v
        else:
            raise ValueError(f"checkpoint state: {path} is a {type(v).__name__}; a state holds "
                             f"numpy arrays, scalars, bytes and dicts")


def _put(d: dict, path: str, value):
    *head, last = path.split("/")
    for k in head:
        d = d.setdefault(k, {})
    d[last] = value


def save_state(path: str, state: dict):
    """Write ``state`` as an ``.npz`` and fsync it."""
    arrays, meta = {}, {"scalars": {}, "bytes": [], "dicts": []}
    _flatten(state, "", arrays, meta)
    arrays["__meta__"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
        fh.flush()
        os.fsync(fh.fileno())


def load_state(path: str) -> dict:
    """The dict ``save_state`` wrote."""
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(bytes(z["__meta__"]).decode())
        out: dict = {}
        for p in meta["dicts"]:
            if p:
                _put(out, p, {})
        for name in z.files:
            if name == "__meta__":
                continue
            _put(out, name, bytes(z[name]) if name in meta["bytes"] else z[name])
    for p, v in meta["scalars"].items():
        _put(out, p, v)
    return out


# -- code and scene identity ----------------------------------------------------------------
def code_version() -> dict:
    """The package version and a SHA-256 of every ``.py`` file of the solver packages (path
    and content): two trees of the same hash run the same code, committed or not."""
    from .provenance import git_state, package_version

    h = hashlib.sha256()
    for pkg in PACKAGES:
        for root, dirs, files in os.walk(os.path.join(_SOURCE, pkg)):
            dirs[:] = sorted(d for d in dirs if d != "__pycache__")
            for name in sorted(files):
                if name.endswith(".py"):
                    path = os.path.join(root, name)
                    h.update(os.path.relpath(path, _SOURCE).encode() + b"\0")
                    with open(path, "rb") as fh:
                        h.update(fh.read() + b"\0")
    git = git_state()
    return {"package_version": package_version(), "code_hash": h.hexdigest(),
            "git_commit": git["commit"] if git else None}


def _keys(d, prefix="") -> dict:
    """Dotted key path -> value of a resolved scene dict (arrays of tables indexed)."""
    out = {}
    for k, v in d.items():
        path = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            out.update(_keys(v, path))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for i, x in enumerate(v):
                out.update(_keys(x, f"{path}[{i}]"))
            out[f"{path}.count"] = len(v)
        else:
            out[path] = v
    return out


def _plain(d: dict) -> dict:
    """``d`` as JSON reads it back (tuples become lists), so that a stored scene compares."""
    return json.loads(json.dumps(d))


def scene_differences(old: dict, new: dict) -> tuple[list[str], list[str]]:
    """(refused, allowed): one line per key whose value differs between the checkpoint's
    resolved scene ``old`` and the restart's ``new``."""
    a, b = _keys(_plain(old)), _keys(_plain(new))
    refused, allowed = [], []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k, "(not set)"), b.get(k, "(not set)")
        if va == vb:
            continue
        line = f"{k}: {va!r} in the checkpoint, {vb!r} now"
        (allowed if k.startswith(ALLOWED) else refused).append(line)
    return refused, allowed


def scene_hash(resolved: dict) -> str:
    """SHA-256 of the resolved scene without the keys a restart may change."""
    keys = {k: v for k, v in _keys(_plain(resolved)).items() if not k.startswith(ALLOWED)}
    return hashlib.sha256(json.dumps(keys, sort_keys=True, default=repr).encode()).hexdigest()


# -- writing ----------------------------------------------------------------------------------
def _fsync_dir(path: str):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def checkpoint_name(step: int) -> str:
    return f"{step:08d}"


def write_checkpoint(run_dir: str, step: int, record: dict, states: dict[str, dict],
                     keep: int, during=None) -> str:
    """Write the checkpoint of ``step`` atomically (module docstring), keep the last ``keep``;
    returns its folder.  ``during``: called once the state files are in the temporary folder
    (the fault hook's checkpoint fault, coupling/faults.py)."""
    root = os.path.join(run_dir, FOLDER)
    os.makedirs(root, exist_ok=True)
    final = os.path.join(root, checkpoint_name(step))
    tmp = os.path.join(root, f".{checkpoint_name(step)}.tmp{os.getpid()}")
    for name in os.listdir(root):   # what a write cut short left (one coordinator per run)
        if (name.startswith(".") and ".tmp" in name) or ".old" in name:
            shutil.rmtree(os.path.join(root, name), ignore_errors=True)
    os.makedirs(tmp)
    for name, state in states.items():
        save_state(os.path.join(tmp, f"{name}.npz"), state)
    if during is not None:
        during()
    with open(os.path.join(tmp, RECORD), "w") as fh:
        json.dump({**record, "format": FORMAT, "step": step,
                   "processes": sorted(states)}, fh, indent=1)
        fh.flush()
        os.fsync(fh.fileno())
    _fsync_dir(tmp)
    if os.path.isdir(final):          # the same step again (a run restarted before it)
        old = final + f".old{os.getpid()}"
        os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old)
    else:
        os.replace(tmp, final)
    _fsync_dir(root)
    for name in complete_checkpoints(run_dir)[:-keep]:
        shutil.rmtree(os.path.join(root, name))
    return final


def complete_checkpoints(run_dir: str) -> list[str]:
    """Names of the checkpoint folders that were renamed into place, oldest first."""
    root = os.path.join(run_dir, FOLDER)
    if not os.path.isdir(root):
        return []
    return sorted(n for n in os.listdir(root) if n.isdigit()
                  and os.path.isfile(os.path.join(root, n, RECORD)))


# -- reading -----------------------------------------------------------------------------------
@dataclass
class Checkpoint:
    """A checkpoint on disk: its folder, step and the coordinator's record."""
    path: str
    step: int
    record: dict

    def state(self, process: str) -> dict:
        return load_state(os.path.join(self.path, f"{process}.npz"))

    @property
    def time(self) -> float:
        return float(self.record["time"])


def latest(run_dir: str) -> Checkpoint:
    """The newest complete checkpoint of ``run_dir``; RestartError when it is not a run or
    has none."""
    if not os.path.isdir(run_dir):
        raise RestartError(f"--restart {run_dir}: no such folder")
    if not (os.path.isfile(os.path.join(run_dir, "results.h5"))
            and os.path.isfile(os.path.join(run_dir, "config.resolved.toml"))):
        raise RestartError(f"--restart {run_dir}: not a run folder (no results.h5 and "
                           f"config.resolved.toml)")
    names = complete_checkpoints(run_dir)
    if not names:
        raise RestartError(f"--restart {run_dir}: the run has no checkpoint (set "
                           f"[output] checkpoint_interval or checkpoint_wall_minutes)")
    path = os.path.join(run_dir, FOLDER, names[-1])
    with open(os.path.join(path, RECORD)) as fh:
        record = json.load(fh)
    if record.get("format") != FORMAT:
        raise RestartError(f"--restart {run_dir}: checkpoint {names[-1]} has layout "
                           f"{record.get('format')!r}, this code reads {FORMAT}")
    return Checkpoint(path=path, step=int(record["step"]), record=record)


def check_restart(ck: Checkpoint, scene) -> list[str]:
    """Refuse (RestartError) a checkpoint of other code or of a scene that differs from
    ``scene`` in more than ``ALLOWED``; returns the allowed differences, one line each."""
    from .config import resolved_dict

    rec = ck.record
    here = code_version()
    was = rec.get("code", {})
    if was.get("code_hash") != here["code_hash"] or \
            was.get("package_version") != here["package_version"]:
        def text(v):
            return (f"version {v.get('package_version')}, sources {str(v.get('code_hash'))[:12]}"
                    + (f", git {v['git_commit'][:12]}" if v.get("git_commit") else ""))
        raise RestartError(f"checkpoint {ck.path} was written by other code ({text(was)}); "
                           f"this is {text(here)}: a restart continues bit for bit only with "
                           f"the same code")
    refused, allowed = scene_differences(rec["scene"], resolved_dict(scene))
    if refused:
        raise RestartError(f"checkpoint {ck.path} belongs to another scene; these keys "
                           f"differ:\n  " + "\n  ".join(refused))
    if scene.n_steps <= ck.step:
        raise RestartError(f"scene.end_time: {scene.scene.end_time:g} s ends at step "
                           f"{scene.n_steps}, not after the checkpoint at step {ck.step} "
                           f"(t = {ck.time:g} s); give a later --end-time")
    return allowed
