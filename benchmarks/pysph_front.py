"""Surge front of PySPH's 2D dam break against Koshizuka & Oka (1996): the peer comparison of
tests/fluid_solver/test_dam_break.py.  Runs under PySPH's own environment (the one that
``../shared/peers/run_pysph_dam_break.sh`` builds), on the output of its example:

    P=$HOME/.cache/peers; export HOME=$P/pysph_home
    $P/venv_pysph/bin/python ../shared/peers/pysph_db2d.py --scheme sisph --dx 0.02 --tf 0.57 \\
        --timestep 5e-4 --pfreq 40 -d /tmp/pysph_sisph
    $P/venv_pysph/bin/python benchmarks/pysph_front.py /tmp/pysph_sisph 0.02

PySPH's example puts the column's first particle dx from the wall particles at x = 0, so the wall
face is at dx/2 and the column is L = (1 + dx) m wide; the front is the largest fluid x + dx/2
from the wall face, as in our test.  Prints front / K&O - 1 at the K&O times up to t* = 2.5.

``--csv PATH --command "..."`` also writes the whole history, (t*, z/L) per output file, with a
header of comments (PySPH version, the command that made the output, scheme, dx, dt, date): the
peer data of tests/data/dam_break_pysph/.
"""
import argparse
import datetime
import glob

import numpy as np
from pysph.solver.utils import load

#: Koshizuka & Oka 1996, (t sqrt(2g/L), z/L), METHOD.md section 5
KO = np.array([(0.381, 1.111), (0.769, 1.252), (1.153, 1.505), (1.537, 1.892), (1.935, 2.241),
               (2.323, 2.615)])


def front_history(folder, dx):
    L = 1.0 + dx
    tref = np.sqrt(2 * 9.81 / L)
    files = sorted(glob.glob(f"{folder}/dam_break_2d_*.npz"),
                   key=lambda f: int(f.rsplit("_", 1)[1].split(".")[0]))
    hist = []
    for f in files:
        data = load(f)
        x = data["arrays"]["fluid"].x
        # (largest x - wall face at dx/2) + dx/2
        hist.append((data["solver_data"]["t"] * tref, x.max() / L))
    return np.array(hist)


def write_csv(path, folder, hist, *, dx, command, scheme="sisph"):
    """``hist`` as CSV, t* and z/L, under comment lines that say how it was produced."""
    import pysph
    files = sorted(glob.glob(f"{folder}/dam_break_2d_*.npz"))
    dt = float(load(files[-1])["solver_data"]["dt"]) if files else float("nan")
    head = [f"PySPH {pysph.__version__} 2D dam break (pysph.examples.dam_break_2d through "
            f"/work/shared/peers/pysph_db2d.py), scheme {scheme}, dx = {dx} m, dt = {dt:g} s",
            f"column {1 + dx:g} m wide (L), front z = largest fluid x + dx/2 from the wall face "
            f"at dx/2; t* = t sqrt(2 g / L), g = 9.81",
            f"produced {datetime.date.today().isoformat()} by: {command}",
            f"then: benchmarks/pysph_front.py OUT {dx} --csv {path}",
            "t_star,z_over_L"]
    with open(path, "w") as fh:
        fh.write("".join(f"# {line}\n" for line in head))
        for t, z in hist:
            fh.write(f"{t:.5f},{z:.5f}\n")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("folder")
    ap.add_argument("dx", type=float)
    ap.add_argument("--csv")
    ap.add_argument("--command", default="(not given)")
    ap.add_argument("--scheme", default="sisph")
    a = ap.parse_args()
    folder, dx = a.folder, a.dx
    hist = front_history(folder, dx)
    if a.csv:
        write_csv(a.csv, folder, hist, dx=dx, command=a.command, scheme=a.scheme)
    z = np.interp(KO[:, 0], hist[:, 0], hist[:, 1])
    print(f"PySPH front, {folder} (t* up to {hist[-1, 0]:.2f})")
    print("t*      K&O    PySPH   error")
    for (t, k), zz in zip(KO, z):
        print(f"{t:5.3f}  {k:5.3f}  {zz:6.3f}  {100 * (zz / k - 1):+5.1f} %")


if __name__ == "__main__":
    main()
