"""A run's output as a user opens it: the VTKHDF and XDMF files read back with VTK's own readers
(``vtkHDFReader``, ``vtkXdmfReader``, the ones ParaView uses) agree with ``results.h5`` in every
frame: points, cells, array names, component counts, values and times; every results.h5
dataset has a unit; ``monitors.csv`` holds the monitor rows; a run killed mid-way leaves files
that read up to the last frame.

Tiny coupled scenes (paper case 1 coarsened: 2D dx 20 mm, 150 particles; 3D dx 25 mm, 1152
particles; 10 steps, 3 frames), through launch.py.
"""
import csv
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

from coupling.config import MONITOR_KINDS, dumps_toml
from coupling.output import MONITOR_UNITS, monitor_unit

vtk = pytest.importorskip("vtk")
from vtk.util.numpy_support import vtk_to_numpy  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
VTK_VERTEX, VTK_POLY_VERTEX, VTK_LINE, VTK_POLY_LINE = 1, 2, 3, 4
#: results.h5 arrays with 6 columns -> their two 3-component halves in the VTK files
SPLIT = {"displacement": ("displacement", "rotation"),
         "velocity": ("velocity", "angular_velocity"),
         "element_section_forces": ("element_section_force", "element_section_moment")}


#: monitor kinds that need options (given below) or a scene with contact or free bodies
NEEDS_OPTIONS = ("pressure_probe", "support_reaction", "base_shear", "fluid_force",
                 "contact_force", "body_position", "body_velocity")


def _scene(dim, tmp_path):
    data = tomllib.loads((ROOT / f"configs/hydrostatic_bending_beam_{dim}d.toml").read_text())
    data["fluid"]["dx"] = 0.02 if dim == 2 else 0.025
    data["scene"].update(end_time=0.01, dt=1e-3)
    data["structure"]["loads"][0]["duration"] = 0.01
    data["output"]["interval"] = 0.005
    probe = [0.05] * dim
    data["output"]["monitors"] = [
        {"name": k, "kind": k} for k in MONITOR_KINDS if not k.startswith("node_")
        and k not in NEEDS_OPTIONS] + [
        {"name": "support_reaction", "kind": "support_reaction", "node": 1, "dof": "ux"},
        {"name": "base_shear", "kind": "base_shear", "dof": "ux"},
        {"name": "fluid_force", "kind": "fluid_force", "dof": "ux"},
        {"name": "probe", "kind": "pressure_probe", "point": probe},
        {"name": "tip_ux", "kind": "node_displacement", "node": 2, "dof": "ux"},
        {"name": "tip_vrz" if dim == 2 else "tip_vry", "kind": "node_velocity", "node": 2,
         "dof": "rz" if dim == 2 else "ry", "every": 2}]
    path = tmp_path / f"scene_{dim}d.toml"
    path.write_text(dumps_toml(data))
    return path, data


@pytest.fixture(scope="module", params=[2, 3], ids=["2d", "3d"])
def run(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(f"vtk{request.param}d")
    path, data = _scene(request.param, tmp)
    out = tmp / "out"
    r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(path), "--out", str(out),
                        "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return out, data


def _frames(out, source):
    with h5py.File(out / "results.h5", "r") as f:
        return [(float(g.attrs["time"]), {k: g[k][:] for k in g})
                for _, g in sorted(f[f"{source}/frames"].items())]


def _pad(a):
    return np.column_stack([a, np.zeros(len(a))]) if a.ndim == 2 and a.shape[1] == 2 else a


def _expected(source, fields, xdmf):
    """(points, connectivity, point arrays, cell arrays) the VTK files must show for one frame
    of results.h5, built here from the format's rules, not by the writer's code."""
    geo = "x" if source == "fluid" else "nodes"
    points = _pad(fields[geo])
    conn = (np.arange(len(points)) if source == "fluid" else fields["elements"].reshape(-1))
    pdata, cdata = {}, {}
    for k, v in fields.items():
        if k in (geo, "elements"):
            continue
        target = cdata if k.startswith("element_") else pdata
        if k in SPLIT:
            target[SPLIT[k][0]], target[SPLIT[k][1]] = v[:, :3], v[:, 3:]
            continue
        v = _pad(v) if target is pdata else v
        if xdmf and v.ndim == 2 and v.shape[1] not in (1, 3):  # XDMF: one scalar per column
            for c in range(v.shape[1]):
                target[f"{k}_{c}"] = v[:, c]
        else:
            target[k] = v
    return points, conn, pdata, cdata


def _arrays(attrs):
    return {attrs.GetArrayName(i): vtk_to_numpy(attrs.GetArray(i))
            for i in range(attrs.GetNumberOfArrays())}


def _check_frame(o, source, fields, xdmf, where):
    points, conn, pdata, cdata = _expected(source, fields, xdmf)
    got_pts = vtk_to_numpy(o.GetPoints().GetData())
    assert got_pts.shape == points.shape and np.array_equal(got_pts, points), where
    n_cells = len(conn) if source == "fluid" else len(fields["elements"])
    assert o.GetNumberOfCells() == n_cells, where
    types = {o.GetCellType(i) for i in range(n_cells)}
    ids = []
    for i in range(n_cells):
        c = o.GetCell(i).GetPointIds()
        ids += [c.GetId(j) for j in range(c.GetNumberOfIds())]
    assert np.array_equal(ids, conn), where
    if source == "fluid":
        assert types <= {VTK_VERTEX, VTK_POLY_VERTEX} and types, where
    else:
        assert types <= {VTK_LINE, VTK_POLY_LINE} and types, where
    for want, got, kind in ((pdata, _arrays(o.GetPointData()), "point"),
                            (cdata, _arrays(o.GetCellData()), "cell")):
        assert set(got) == set(want), (where, kind, sorted(got), sorted(want))
        for k, v in want.items():
            g = got[k]
            ncomp = 1 if v.ndim == 1 else v.shape[1]
            g2 = g.reshape(len(g), -1)
            assert g2.shape == (len(v), ncomp), (where, k, g.shape, v.shape)
            assert np.array_equal(g2.reshape(v.shape), v.astype(g.dtype), equal_nan=True), \
                (where, k)


def _times(reader):
    return list(reader.GetOutputInformation(0).Get(
        vtk.vtkStreamingDemandDrivenPipeline.TIME_STEPS()))


@pytest.mark.parametrize("source", ["fluid", "structure"])
@pytest.mark.parametrize("fmt", ["vtkhdf", "xdmf"])
def test_vtk_readers_show_every_frame_as_in_results_h5(run, source, fmt):
    out, _ = run
    frames = _frames(out, source)
    assert len(frames) == 3                                  # t = 0, 5, 10 ms
    reader = vtk.vtkHDFReader() if fmt == "vtkhdf" else vtk.vtkXdmfReader()
    reader.SetFileName(str(out / f"results_{source}.{fmt}"))
    reader.UpdateInformation()
    assert _times(reader) == pytest.approx([t for t, _ in frames], abs=1e-12)
    for t, fields in frames:
        reader.UpdateTimeStep(t)                             # what ParaView's time slider does
        o = reader.GetOutputDataObject(0)
        _check_frame(o, source, fields, fmt == "xdmf", f"{fmt} {source} t = {t}")


def test_every_monitor_kind_has_a_unit():
    assert set(MONITOR_UNITS) == set(MONITOR_KINDS)


def test_every_dataset_has_a_unit_and_monitors_csv_holds_the_rows(run):
    out, data = run
    dim = data["scene"]["dimension"]
    missing = []
    with h5py.File(out / "results.h5", "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and obj.attrs.get("units", "unknown") == "unknown":
                missing.append(name)
        f.visititems(visit)
        assert not missing, missing
        g = f["monitors"]
        assert g["time"].attrs["units"] == "s"
        units = {m["name"]: monitor_unit(m["kind"], dim, m.get("dof"))
                 for m in data["output"]["monitors"]}
        for name, unit in units.items():
            assert g[name].attrs["units"] == unit, name
        assert f["fluid/frames/000000/vol"].attrs["units"] == ("m^2" if dim == 2 else "m^3")
        assert f["structure/frames/000000/displacement"].attrs["units"] == \
            "m, m, m, rad, rad, rad"
        h5 = {k: g[k][:] for k in g}
    per_m = "/m" if dim == 2 else ""
    assert units["kinetic_energy"] == f"J{per_m}" and units["mass"] == f"kg{per_m}"
    assert units["tip_ux"] == "m" and units["probe"] == "Pa"
    assert units["tip_vrz" if dim == 2 else "tip_vry"] == "rad/s"
    with open(out / "monitors.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["step", "time [s]"] + [f"{n} [{u}]" for n, u in units.items()]
    body = np.array([[float(x) for x in r] for r in rows[1:]])
    assert len(body) == 10 == len(h5["step"])
    assert np.array_equal(body[:, 0], h5["step"]) and np.array_equal(body[:, 1], h5["time"])
    for k, name in enumerate(units):  # full precision: bit-identical to results.h5, NaN too
        assert np.array_equal(body[:, 2 + k], h5[name], equal_nan=True), name
    assert np.isnan(h5[list(units)[-1]][0])   # the every = 2 monitor is not evaluated at step 1


def test_a_run_killed_mid_way_leaves_readable_vtk_files(tmp_path):
    """Two frames written, then the process dies without closing anything (os._exit)."""
    script = textwrap.dedent(f"""
        import os, numpy as np
        from coupling.output import RunOutput
        out = RunOutput(path={str(tmp_path / 'results.h5')!r}, scene_name="s", run_id="r",
                        dimension=2, config_text="", monitors={{"ke": "J/m"}}, xdmf=True)
        for i in range(2):
            n = 4 + i
            out.write_monitors(i + 1, 0.1 * i, {{"ke": 0.5 * i}})
            out.write_frame("fluid", i, 0.1 * i, {{"x": np.full((n, 2), float(i)),
                                                  "v": np.ones((n, 2)), "p": np.arange(n) * 1.0}})
            out.write_frame("structure", i, 0.1 * i, {{
                "nodes": np.zeros((3, 3)) + i, "elements": np.array([[0, 1], [1, 2]]),
                "displacement": np.full((3, 6), float(i)), "element_strain": np.zeros(2)}})
        os._exit(3)
    """)
    r = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 3, r.stderr
    for source, n_cells in (("fluid", [4, 5]), ("structure", [2, 2])):
        reader = vtk.vtkHDFReader()
        reader.SetFileName(str(tmp_path / f"results_{source}.vtkhdf"))
        reader.UpdateInformation()
        assert _times(reader) == pytest.approx([0.0, 0.1])
        for (t, n) in zip((0.0, 0.1), n_cells):
            reader.UpdateTimeStep(t)
            o = reader.GetOutputDataObject(0)
            assert o.GetNumberOfCells() == n
            assert vtk_to_numpy(o.GetPoints().GetData())[0, 0] == round(t * 10)
    rows = (tmp_path / "monitors.csv").read_text().splitlines()
    assert rows == ["step,time [s],ke [J/m]", "1,0.0,0.0", "2,0.1,0.5"]


def test_particle_counts_that_change_and_stay(tmp_path):
    """Frames with 5, 5, 7, 7, 4 particles: new cells where the count changes, the previous
    frame's cells read again where it stays; every frame reads back its own points."""
    from coupling.vtkhdf import VtkHdfSeries, fluid_frame
    rng = np.random.default_rng(1)
    series = VtkHdfSeries(str(tmp_path / "f.vtkhdf"))
    frames = [rng.random((n, 3)) for n in (5, 5, 7, 7, 4)]
    for i, x in enumerate(frames):
        series.write(fluid_frame({"x": x, "v": -x, "p": x[:, 0]}, 0.1 * i, {}))
    series.close()
    with h5py.File(tmp_path / "f.vtkhdf", "r") as f:
        assert list(f["VTKHDF/Steps/PartOffsets"]) == [0, 0, 1, 1, 2]   # 3 cell partitions
        assert f["VTKHDF/Vertices/Connectivity"].shape == (5 + 7 + 4,)
    reader = vtk.vtkHDFReader()
    reader.SetFileName(str(tmp_path / "f.vtkhdf"))
    reader.UpdateInformation()
    for i, x in enumerate(frames):
        reader.UpdateTimeStep(0.1 * i)
        o = reader.GetOutputDataObject(0)
        assert np.array_equal(vtk_to_numpy(o.GetPoints().GetData()), x)
        assert np.array_equal(vtk_to_numpy(o.GetPointData().GetArray("v")), -x)
        assert o.GetNumberOfCells() == len(x)
        assert np.array_equal(vtk_to_numpy(o.GetVerts().GetConnectivityArray()), np.arange(len(x)))
