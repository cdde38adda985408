"""The beam solver is swappable (issue 6): the same scenes through ``asi_gauss`` and
``opensees``, each against published values and against each other.

1. Free vibration in air (``configs/cantilever_free_vibration_air.toml``, paper case 2,
   METHOD.md section 4): first-mode frequency and damping ratio fitted from the tip history.
2. Elastic large deflection (``configs/cantilever_large_deflection.toml``) at P L^2/EI = 1
   and 5 against Mattiasson (1981) (METHOD.md section 5).
3. A short coupled run of the quickstart scene (plate moved upstream to x = 0.35 m to keep
   it short) through ``launch.py`` once per solver: the tip-displacement histories agree
   within a stated tolerance over the first ~45 ms of loading, and the fluid process is
   the same in both runs (same resolved config, same setup, same initial particles, the
   same fluid state up to round-off until the water reaches the plate).

Both solvers are driven through the ``BeamSolver`` interface only (``step``, ``commit``,
``displacements``), built by ``structure_solver.interface.solver_class(name)`` exactly as
the structure process builds them.  OpenSees keeps one model per process: every OpenSees
solver here is built, stepped to the end and dropped before the next one is built.
Skipped without OpenSeesPy.
"""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

# the OpenSees solver module turns a broken openseespy (missing libblas: RuntimeError) into
# ImportError, so this skips cleanly in both cases
pytest.importorskip("structure_solver.opensees.solver")
pytest.importorskip("openseespy.opensees")
h5py = pytest.importorskip("h5py")
from scipy.optimize import curve_fit  # noqa: E402

from coupling.config import dumps_toml, load_scene  # noqa: E402
from structure_solver.interface import solver_class  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
SOLVERS = ("asi_gauss", "opensees")


def make_solver(name, scene, params=None, dt=None, gravity=None):
    params = scene.structure if params is None else params
    dt = (params.dt or scene.dt) if dt is None else dt
    return solver_class(name)(params=params, dimension=scene.dimension,
                              gravity=scene.scene.gravity if gravity is None else gravity, dt=dt)


# ----------------------------------------------------------------------------------------
# 1. cantilever free vibration in air
# ----------------------------------------------------------------------------------------
F_AIR = 7.26            # Hz, measured in air (METHOD.md section 4, paper case 2)
ZETA_AIR = 0.0018       # damping ratio in air (the scene's Rayleigh damping targets it)
EB_RATIO = (4.694091 / 1.875104) ** 2      # f2 / f1 of an Euler-Bernoulli cantilever
FREE_VIBRATION_TIME = 0.5                   # s: 3.6 periods of mode 1


def _damped(t, A, f, z, phase):
    return A * np.exp(-z * 2 * np.pi * f * t) * np.cos(2 * np.pi * f * np.sqrt(1 - z * z) * t
                                                       + phase)


def _two_modes(t, A1, f1, z1, ph1, A2, f2, z2, ph2, c):
    return _damped(t, A1, f1, z1, ph1) + _damped(t, A2, f2, z2, ph2) + c


def fit_modes(t, u):
    """FFT peaks of ``u`` (Hann window, 16x zero padding) for modes 1 and 2, refined by a
    least-squares fit of two damped cosines; returns (f1, zeta1, f2, zeta2) and the rms
    residual relative to the mode-1 amplitude."""
    dt = t[1] - t[0]
    w = (u - u.mean()) * np.hanning(u.size)
    freqs = np.fft.rfftfreq(16 * u.size, dt)
    spec = np.abs(np.fft.rfft(w, 16 * u.size))
    spec[0] = 0.0
    f1 = freqs[np.argmax(spec)]
    above = freqs > 3.0 * f1
    f2 = freqs[above][np.argmax(spec[above])]
    A = 0.5 * np.ptp(u)
    p0 = [A, f1, ZETA_AIR, 0.0, 0.1 * A, f2, ZETA_AIR, 0.0, 0.0]
    p, _ = curve_fit(_two_modes, t - t[0], u, p0=p0, maxfev=20000)
    resid = np.sqrt(np.mean((_two_modes(t - t[0], *p) - u) ** 2)) / abs(p[0])
    return (p[1], p[2], p[5], p[6]), resid


@pytest.fixture(scope="module")
def free_vibration():
    """Tip ux history after the scene's impulsive 200 N tip load (0.01 s), per solver."""
    scene = load_scene(CONFIGS / "cantilever_free_vibration_air.toml")
    out = {}
    for name in SOLVERS:
        s = make_solver(name, scene)
        dt = s.dt
        tip = s.model.node_row(2)
        ext = np.zeros((s.model.n_nodes, 6))
        n = int(round(FREE_VIBRATION_TIME / dt))
        t = dt * np.arange(1, n + 1)
        u = np.empty(n)
        for k in range(n):
            s.step(t[k], ext)
            s.commit()
            u[k] = s.displacements()[tip, 0]
        free = t >= 0.02                         # after the impulse (ends at 0.01 s)
        out[name] = fit_modes(t[free], u[free])
        del s
    return out


@pytest.mark.parametrize("name", SOLVERS)
def test_free_vibration_in_air_matches_the_paper(free_vibration, name):
    """First mode within 1 % of the measured 7.26 Hz (issue 6).  The scene's length puts the
    12-element mesh's first mode at 7.26 Hz; self-weight (axial compression W/W_cr = 0.3 %)
    lowers it by about 0.15 %, HHT alpha = -0.2 at w dt = 0.023 elongates the period by
    < 1e-4, and the two-mode fit is stable to 1e-5 Hz between 0.4 and 1 s of record.
    Damping ratio within 5 % of 0.0018 (the Rayleigh damping is fitted to it at modes 1
    and 2; HHT adds < 1e-5 at w dt = 0.023; fit scatter 2e-5).  Second mode within 2 % of
    the Euler-Bernoulli ratio 6.267 f1 (12 lumped-mass elements and shear lower it ~1 %)."""
    (f1, z1, f2, z2), resid = free_vibration[name]
    assert resid < 0.02                  # two damped cosines describe the history
    assert f1 == pytest.approx(F_AIR, rel=0.01)
    assert z1 == pytest.approx(ZETA_AIR, rel=0.05)
    assert f2 == pytest.approx(EB_RATIO * f1, rel=0.02)
    assert z2 == pytest.approx(ZETA_AIR, rel=0.10)


def test_free_vibration_in_air_agrees_between_solvers(free_vibration):
    """First-mode frequencies within 0.5 % of each other, second modes within 1 %: the same
    mesh, lumped mass, HHT and Rayleigh damping; only the element differs (ASI-Gauss linear
    Timoshenko subsets vs OpenSees' exact force-based element), whose discretisation error
    on these modes is < 0.1 % (mode 1) and ~0.5 % (mode 2) at 12 elements."""
    (fa, za, f2a, _), _ = free_vibration["asi_gauss"]
    (fo, zo, f2o, _), _ = free_vibration["opensees"]
    assert fo == pytest.approx(fa, rel=0.005)
    assert f2o == pytest.approx(f2a, rel=0.01)
    assert zo == pytest.approx(za, rel=0.05)


# ----------------------------------------------------------------------------------------
# 2. elastic large deflection
# ----------------------------------------------------------------------------------------
# Mattiasson (1981), METHOD.md section 5: P L^2/EI -> (w/L, u/L, tip rotation or None)
MATTIASSON = {1.0: (0.30172, 0.05643, 0.46135), 5.0: (0.71379, 0.38763, None)}


@pytest.fixture(scope="module")
def large_deflection():
    """The scene's cantilever (20 elements, L = 1 m, EI = 166.67 N m^2, its tip load scaled
    to P L^2/EI = k) reached quasi-statically through ``step``: steps of 1 s >> the first
    period (0.12 s) with HHT alpha = -1/3 (spectral radius 0.5 at w dt -> infinity), the load
    ramped over 10 s, 40 steps; the dynamic part decays by 0.5 per step.  Both solvers
    offer ``step``; only asi_gauss has a static path, so ``step`` is the like-for-like one."""
    scene = load_scene(CONFIGS / "cantilever_large_deflection.toml")
    p = scene.structure
    (load,) = p.loads
    m = scene.structure.materials[0]
    width = scene.structure.sections[0].width
    EI = m.E * width ** 4 / 12.0
    L = 1.0
    assert abs(load.value) * L ** 2 / EI == pytest.approx(5.0, rel=1e-8)
    out = {}
    for k in MATTIASSON:
        for name in SOLVERS:
            params = dataclasses.replace(p, hht_alpha=-1.0 / 3.0, loads=(dataclasses.replace(
                load, value=load.value * k / 5.0, time_function="ramp", duration=10.0),))
            s = make_solver(name, scene, params=params, dt=1.0)
            tip = s.model.node_row(2)
            assert s.nodes[tip, 0] == pytest.approx(L)
            ext = np.zeros((s.model.n_nodes, 6))
            for j in range(40):
                before = s.displacements()[tip]
                s.step(j + 1.0, ext)
                s.commit()
            d = s.displacements()[tip]
            out[k, name] = (-d[1] / L, -d[0] / L, -d[5], float(np.abs(d - before).max()))
            del s
    return out


@pytest.mark.parametrize("k", sorted(MATTIASSON))
@pytest.mark.parametrize("name", SOLVERS)
def test_large_deflection_matches_mattiasson(large_deflection, name, k):
    """w/L, u/L (and the tip rotation at k = 1) within 1 % of Mattiasson (issue 6): 20
    elements discretise the elastica to < 1e-3 (measured), shear adds ~1e-4 (L/h = 100)."""
    w, u, rot, last_change = large_deflection[k, name]
    assert last_change < 1e-9                       # settled: static equilibrium
    w_ref, u_ref, rot_ref = MATTIASSON[k]
    assert w == pytest.approx(w_ref, rel=0.01)
    assert u == pytest.approx(u_ref, rel=0.01)
    if rot_ref is not None:
        assert rot == pytest.approx(rot_ref, rel=0.01)


@pytest.mark.parametrize("k", sorted(MATTIASSON))
def test_large_deflection_agrees_between_solvers(large_deflection, k):
    """Within 1 % of each other (issue 6; measured <= 4e-4): both converge to the elastica,
    the co-rotational formulations differ only at the element level."""
    a, o = large_deflection[k, "asi_gauss"], large_deflection[k, "opensees"]
    assert o[0] == pytest.approx(a[0], rel=0.01)
    assert o[1] == pytest.approx(a[1], rel=0.01)
    assert o[2] == pytest.approx(a[2], rel=0.01)


# ----------------------------------------------------------------------------------------
# 3. the quickstart scene, coupled, through launch.py
# ----------------------------------------------------------------------------------------
# The test's copy of configs/quickstart.toml moves the plate from x = 0.6 m to x = 0.35 m so
# that the water reaches it at t = 0.086 s instead of ~0.19 s (the full scene would take
# twice as long per run); everything else, the fluid in particular, is the quickstart scene.
PLATE_X = 0.35
TOUCH = 1e-9             # m: |tip_ux| above this = the water has reached the plate
WINDOW = 0.045           # s after the water reaches the plate: ~1 period of the plate's
                         # first mode in air (24 Hz), the part of the response that is
                         # reproducible (below)
END_TIME = 0.14          # 280 coupling steps per run, ~35 s on two free cores
# Tip histories are compared from the start to WINDOW after contact.  Later the splashing
# impact makes the history irreproducible: asi_gauss against itself after a change of its
# last bits (newton_tolerance 1e-8 -> 1e-11, or a refactoring of the solver) differs by up to
# 30 % of max |tip_ux| by 0.15-0.17 s, but by < 5 % within the window (measured).
# Tolerance within the window, relative to max |tip_ux| of the asi_gauss run: 20 % on the
# largest difference (+ 10 um), 25 % on the L2 difference.  The elements differ where the
# water first loads the plate: a static load on the plate's lowest interior node (mid-node
# of the first ASI-Gauss subset) gives a 13 % larger tip deflection with the 3-subset
# ASI-Gauss plate than with OpenSees' exact force-based element (at the subset end nodes
# they agree to 1e-7; measured), so asi_gauss deflects ~13 % more in the first milliseconds;
# measured over the window: 14 % (max), 17 % (L2).  A solver that loses or misscales the
# fluid loads or the motion (no load, sign, a factor 2 in stiffness) differs by > 50 %.
HISTORY_MAX_TOL = 0.20
HISTORY_L2_TOL = 0.25
HISTORY_FLOOR = 1e-5     # m


def _scene_copy(tmp_path, solver):
    data = tomllib.loads((CONFIGS / "quickstart.toml").read_text())
    data["structure"]["solver"] = solver
    for node in data["structure"]["nodes"]:
        assert node["x"][0] == 0.6
        node["x"][0] = PLATE_X
    path = tmp_path / f"quickstart_{solver}.toml"
    path.write_text(dumps_toml(data))
    return path


@pytest.fixture(scope="module")
def coupled(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("swap")
    runs = {}
    for solver in SOLVERS:
        out = tmp / solver
        r = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(_scene_copy(tmp, solver)),
                            "--out", str(out), "--end-time", str(END_TIME), "--quiet"],
                           cwd=ROOT, capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, (f"{solver}: launch.py failed\n{r.stdout[-3000:]}\n"
                                   f"{r.stderr[-3000:]}")
        runs[solver] = out
    return runs


def _read(out):
    with h5py.File(out / "results.h5", "r") as f:
        mon = {k: f["monitors"][k][:] for k in ("time", "tip_ux")}
        frames = {}
        for key, g in f["fluid/frames"].items():
            frames[key] = (float(g.attrs["time"]), {k: g[k][:] for k in g})
    return mon, frames


@pytest.fixture(scope="module")
def coupled_data(coupled):
    return {s: _read(out) for s, out in coupled.items()}


def test_coupled_runs_use_the_same_fluid_process(coupled, coupled_data):
    """The fluid side is the same in both runs: the resolved config differs only in
    ``[structure] solver``; the same fluid setup and meta; the initial particles (frame 0,
    fluid and member particles) bit-identical; until the water reaches the plate the fluid
    particles agree to round-off (bit-identity is impossible: the member particles move
    by the plate's self-weight axial vibration, which the two solvers integrate to different
    round-off, and the PPE is one Krylov solve over fluid and member particles, so its
    iterates carry that difference everywhere at the solver tolerance); after that the
    fluid does respond to the structure (the coupling is two-way)."""
    a, o = (tomllib.loads((coupled[s] / "config.resolved.toml").read_text()) for s in SOLVERS)
    assert a["structure"].pop("solver") == "asi_gauss"
    assert o["structure"].pop("solver") == "opensees"
    assert a == o                                   # [fluid] included, every default filled
    assert "fluid" in a and a["fluid"]["dx"] == 0.005
    sa, so = (json.loads((coupled[s] / "summary.json").read_text()) for s in SOLVERS)
    assert sa["status"] == so["status"] == "ok"
    assert sa["steps"] == so["steps"] == int(round(END_TIME / 5e-4))
    assert sa["setup"]["fluid"] == so["setup"]["fluid"]
    assert sa["setup"]["fluid"]["n_fluid"] == 3000
    assert sa["meta"]["fluid"] == so["meta"]["fluid"]
    assert (sa["meta"]["structure"]["solver"], so["meta"]["structure"]["solver"]) == SOLVERS

    (ma, fa), (mo, fo) = coupled_data["asi_gauss"], coupled_data["opensees"]
    np.testing.assert_array_equal(ma["time"], mo["time"])
    assert sorted(fa) == sorted(fo)
    t_touch = ma["time"][np.argmax(np.abs(ma["tip_ux"]) > TOUCH)]
    assert 0.06 < t_touch < 0.11                     # front at x = 0.34 m (surge)
    keys = sorted(fa)
    t0, a0 = fa[keys[0]]
    assert t0 == 0.0
    for field, value in a0.items():                 # frame 0: bit-identical
        np.testing.assert_array_equal(value, fo[keys[0]][1][field], err_msg=field)
    before = [k for k in keys[1:] if fa[k][0] < t_touch]
    assert len(before) >= 3
    kind = a0["kind"]
    fluid = kind == 0
    solid = kind == 1
    assert fluid.sum() == 3000 and solid.sum() > 0
    # member particles before contact: apart by at most the self-weight axial shortening
    # 2 x rho g L^2 / 2E = 4.3e-6 m of the rubber plate (dynamic peak of a suddenly applied
    # weight); fluid particles: 1e-8 m (2e-6 dx; measured 1.1e-9 m, the member particles'
    # difference reaching the fluid through PPE solves stopped at the 1e-6 residual),
    # 1e-6 m/s, 1e-3 Pa (3e-7 rho g H)
    sag = 1100.0 * 9.81 * 0.2 ** 2 / 1.0e8
    for k in before:
        fa_k, fo_k = fa[k][1], fo[k][1]
        np.testing.assert_array_equal(fa_k["kind"], fo_k["kind"])
        np.testing.assert_array_equal(fa_k["vol"][fluid], fo_k["vol"][fluid])
        assert np.abs(fa_k["x"][solid] - fo_k["x"][solid]).max() < sag
        assert np.abs(fa_k["x"][fluid] - fo_k["x"][fluid]).max() < 1e-8, k
        assert np.abs(fa_k["v"][fluid] - fo_k["v"][fluid]).max() < 1e-6, k
        assert np.abs(fa_k["p"][fluid] - fo_k["p"][fluid]).max() < 1e-3, k
        assert np.abs(fa_k["rho"][fluid] - fo_k["rho"][fluid]).max() < 1e-4, k
    last = fa[keys[-1]][1]["x"][fluid] - fo[keys[-1]][1]["x"][fluid]
    assert np.abs(last).max() > 1e-3                 # the fluid felt the plate's motion


def test_coupled_tip_histories_agree(coupled_data):
    """Tip ux histories of the two runs up to WINDOW after the water reaches the plate: the
    largest difference <= 20 % of max |tip_ux| of the asi_gauss run + 10 um, the L2
    difference <= 25 % (see HISTORY_MAX_TOL for why); the plate really is loaded in the
    window (max tip_ux > 1 mm, 100 x the floor, pushed downstream in both runs)."""
    (ma, _), (mo, _) = coupled_data["asi_gauss"], coupled_data["opensees"]
    t, ua, uo = ma["time"], ma["tip_ux"], mo["tip_ux"]
    t_touch = t[np.argmax(np.abs(ua) > TOUCH)]
    assert t_touch + WINDOW < t[-1]
    w = t <= t_touch + WINDOW
    ua, uo = ua[w], uo[w]
    scale = np.abs(ua).max()
    assert scale > 1e-3
    assert ua.max() == scale and uo.max() > 1e-3    # pushed in +x by the bore
    diff = np.abs(uo - ua)
    assert diff.max() <= HISTORY_MAX_TOL * scale + HISTORY_FLOOR, (diff.max(), scale)
    assert np.linalg.norm(uo - ua) <= HISTORY_L2_TOL * np.linalg.norm(ua)
