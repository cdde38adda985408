"""ASI-Gauss dynamics: Timoshenko cantilever frequencies, HHT energy behaviour, Rayleigh
damping by logarithmic decrement, divergence and commit/revert."""
import re

import numpy as np
import pytest

from structure_solver.asi_gauss.examples import cantilever
from structure_solver.asi_gauss.solver import AsiGaussSolver
from structure_solver.interface import StructureDivergence
from structure_solver.params import DampingParams

TIMOSHENKO = np.array([80.90, 484.85, 1275.3])     # METHOD.md section 5, Hz


def _solver(p, dim=2, dt=1e-4):
    return AsiGaussSolver(params=p, dimension=dim, gravity=(0.0,) * dim, dt=dt)


def _bending_frequencies(s, n):
    f, V = s.natural_frequencies(2 * n + 2, modes=True)
    bending = np.abs(V[:, :, 1]).max(axis=1) > np.abs(V[:, :, 0]).max(axis=1)
    return f[bending][:n]


def test_cantilever_frequencies_converge_to_timoshenko_theory():
    # steel, L = 1 m, square, L/h = 10, kappa = 5/6, nu = 0.3; issue 4 tolerances with 12
    # elements: first mode 0.5 %, second and third 2 %; error falls with 4 / 8 / 12 elements
    errors = []
    for subsets in (2, 4, 6):
        s = _solver(cantilever(subsets=subsets))
        errors.append(np.abs(_bending_frequencies(s, 3) / TIMOSHENKO - 1.0))
    errors = np.array(errors)
    assert errors[-1, 0] < 0.005
    assert np.all(errors[-1, 1:] < 0.02)
    assert np.all(np.diff(errors[:, :2], axis=0) < 0)
    assert errors[-1, 2] < errors[0, 2]


def test_consistent_mass_first_mode_converges():
    # consistent mass (linear interpolation): first mode within 0.5 % of 80.90 Hz with 12
    # elements, the error falling with 4 / 8 / 12 elements
    f1 = [_bending_frequencies(_solver(cantilever(subsets=n, mass="consistent")), 1)[0]
          for n in (2, 4, 6)]
    assert abs(f1[-1] / TIMOSHENKO[0] - 1) < 0.005
    assert np.all(np.diff(np.abs(np.array(f1) / TIMOSHENKO[0] - 1)) < 0)


def _free_vibration(alpha, *, mode, steps_per_period, periods, damping=None, period_mode=0,
                    subsets=2):
    s = _solver(cantilever(subsets=subsets, hht_alpha=alpha, damping=damping))
    f, V = s.natural_frequencies(6, modes=True)
    shape = V[mode] / np.abs(V[mode][:, 1]).max()
    s.set_initial_velocity(shape * 2 * np.pi * f[mode] * 1e-5)      # tip amplitude 1e-5 m
    dt = 1.0 / f[period_mode] / steps_per_period
    ext = np.zeros((s.model.n_nodes, 6))
    e0 = sum(s.energy())
    energy, tip = [], []
    for k in range(int(round(periods * steps_per_period))):
        s.step((k + 1) * dt, ext)
        s.commit()
        energy.append(sum(s.energy()))
        tip.append(s.displacements()[1, 1])
    return f, e0, np.array(energy), np.array(tip)


def test_hht_alpha_zero_conserves_energy_over_100_periods():
    # trapezoidal rule (alpha = 0) on an undamped beam at small amplitude: 0.1 % (issue 4)
    _, e0, energy, _ = _free_vibration(0.0, mode=0, steps_per_period=20, periods=100)
    assert np.abs(energy / e0 - 1.0).max() < 1e-3


def test_hht_alpha_minus_third_damps_high_modes_only():
    # third mode at dt = T1/20 (w3 dt ~ 5): HHT alpha = -1/3 removes most of its energy in 40
    # steps, alpha = 0 keeps it (1e-6); the first mode (w1 dt = 0.31) loses < 3 % in them
    _, e0, high, _ = _free_vibration(-1.0 / 3.0, mode=2, steps_per_period=20, periods=2)
    assert high[-1] / e0 < 0.05
    _, e0, keep, _ = _free_vibration(0.0, mode=2, steps_per_period=20, periods=2)
    assert abs(keep[-1] / e0 - 1.0) < 1e-6
    _, e0, low, _ = _free_vibration(-1.0 / 3.0, mode=0, steps_per_period=20, periods=2)
    assert 0.97 < low[-1] / e0 < 1.0


def test_rayleigh_damping_ratio_by_logarithmic_decrement():
    # zeta = 0.02 at the first two frequencies; decrement of the tip over 9 cycles of pure
    # mode-1 vibration, alpha = 0 (no algorithmic damping), 100 steps per period; 2 %
    s = _solver(cantilever(subsets=2))
    f = s.natural_frequencies(2)
    zeta = 0.02
    _, _, _, tip = _free_vibration(0.0, mode=0, steps_per_period=100, periods=10,
                                   damping=DampingParams(ratios=(zeta, zeta),
                                                         frequencies=tuple(f)))
    k = np.flatnonzero((tip[1:-1] > tip[:-2]) & (tip[1:-1] >= tip[2:])) + 1
    y0, y1, y2 = tip[k - 1], tip[k], tip[k + 1]
    peaks = y1 - 0.125 * (y2 - y0) ** 2 / (y2 - 2 * y1 + y0)     # parabolic peak value
    n = len(peaks) - 1
    delta = np.log(peaks[0] / peaks[-1]) / n
    assert n >= 8
    assert delta / np.sqrt(4 * np.pi ** 2 + delta ** 2) == pytest.approx(zeta, rel=0.02)


def test_non_converged_step_raises_with_the_residual_history():
    L, b = 1.0, 0.01
    p = cantilever(length=L, width=b, subsets=2, newton_max_iterations=2,
                   tip_load=-20 * 2e11 * b ** 4 / 12 / L ** 2)
    s = _solver(p, dt=1.0)
    with pytest.raises(StructureDivergence) as err:
        s.step(1.0, np.zeros((s.model.n_nodes, 6)))
    assert len(err.value.residuals) >= 3
    assert "did not converge" in str(err.value)
    # the DOF of the largest residual is named: a node of the cantilever (its tip carries the
    # load), with a DOF of the plane frame
    assert re.search(r"largest residual at (node \d+|member \d+ interior node \d+) "
                     r"(ux|uy|rz)\)", str(err.value)), str(err.value)


def test_commit_revert_reset_reproduce_the_trajectory():
    s = _solver(cantilever(subsets=2, tip_load=1e3))
    ext = np.zeros((s.model.n_nodes, 6))
    s.step(1e-4, ext)
    s.commit()
    s.step(2e-4, ext)
    first = s.displacements()
    s.revert()
    s.step(2e-4, ext)
    assert np.array_equal(s.displacements(), first)
    s.reset()
    assert not s.displacements().any() and not s.velocities().any()


def test_self_weight_gives_the_static_deflection_in_the_mean():
    # heavily damped dynamics under gravity settles at the static self-weight deflection;
    # compare with the static path of the same model (1e-4 relative)
    g = (0.0, -9.81)
    p = cantilever(subsets=2, damping=DampingParams(a0=2000.0))
    dyn = AsiGaussSolver(params=p, dimension=2, gravity=g, dt=1e-3)
    ext = np.zeros((dyn.model.n_nodes, 6))
    for k in range(300):
        dyn.step((k + 1) * 1e-3, ext)
        dyn.commit()
    sta = AsiGaussSolver(params=p, dimension=2, gravity=g, dt=1e-3)
    sta.static(0.0, steps=1)
    assert sta.displacements()[1, 1] < 0
    assert dyn.displacements()[1, 1] == pytest.approx(sta.displacements()[1, 1], rel=1e-4)


def test_reactions_balance_weight_scene_and_external_loads():
    # a damped cantilever under gravity, a tip load and an external (fluid-like) tip force
    # settles in static equilibrium: the support reactions balance every load (force: 1e-6
    # relative; base moment: the loads' moment about the support, 1e-4 relative with the
    # small deflection of the load points)
    g = (0.0, -9.81)
    p = cantilever(subsets=2, damping=DampingParams(a0=2000.0), tip_load=-500.0)
    s = AsiGaussSolver(params=p, dimension=2, gravity=g, dt=1e-3)
    ext = np.zeros((s.model.n_nodes, 6))
    tip = s.model.node_row(2)
    ext[tip, 0] = 300.0
    for k in range(300):
        s.step((k + 1) * 1e-3, ext)
        s.commit()
    R = s.reactions()
    weight = s.self_weight()
    base = s.model.node_row(1)
    assert R[base, 0] == pytest.approx(-300.0, rel=1e-6)
    assert R[base, 1] == pytest.approx(500.0 - weight[:, 1].sum(), rel=1e-6)
    free = np.ones(s.model.n_nodes, bool)
    free[base] = False
    assert not R[free].any()
    x = s.model.nodes[:, :2] + s.displacements()[:, :2]
    loads = weight[:, :2] + ext[:, :2]
    loads[tip, 1] += -500.0
    moment = np.sum((x[:, 0] - x[base, 0]) * loads[:, 1] - (x[:, 1] - x[base, 1]) * loads[:, 0])
    assert R[base, 5] == pytest.approx(-moment, rel=1e-4)
