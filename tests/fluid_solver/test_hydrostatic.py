"""Hydrostatic tank: the PPE with IERP walls (eqs 4, 12-14) must hold a still water column.

Analytic target (METHOD.md section 5): p = rho g (H - z).  With p = 0 imposed on the free-surface
particles (METHOD.md section 1) the discrete free surface is the height H_s of the surface
particles' centres, half a spacing below the block top; the test compares with H = H_s (the
block top itself would add a resolution-dependent dx/2 offset, 4 % in L2 at this resolution).
"""
import numpy as np
import pytest

from fluid_solver.params import BlockParams, FluidParams, TankParams
from fluid_solver.solver import FluidSolver

RHO, G = 1000.0, 9.81
NX, NY, DX = 16, 20, 0.01
#: L2 relative pressure error bound, from the issue (1 %)
P_TOL = 0.01
#: spurious speed bound: 0.5 % of the long-wave speed sqrt(g H) (measured ~0.07 %)
V_TOL = 5e-3


def _tank(laplacian):
    params = FluidParams(dx=DX, rho0=RHO, laplacian=laplacian,
                         tank=TankParams(lower=(0.0, 0.0), upper=(NX * DX, 2 * NY * DX)),
                         blocks=(BlockParams(lower=(0.0, 0.0), upper=(NX * DX, NY * DX)),))
    return FluidSolver(params=params, dimension=2, gravity=(0.0, -G), dt=1e-3)


@pytest.mark.parametrize("laplacian", ["full_inverse", "corrected", "morris"])
def test_hydrostatic_pressure_and_rest(laplacian):
    s = _tank(laplacian)
    m0 = s.monitor("mass")
    for _ in range(150):
        report = s.advance()
    x, p = s.x[:s.n_fluid], s.p[:s.n_fluid]
    H = x[:, 1].max()                       # surface particle centres (p = 0 there)
    exact = RHO * G * (H - x[:, 1])
    err = np.linalg.norm(p - exact) / np.linalg.norm(exact)
    assert err < P_TOL, f"{laplacian}: L2 pressure error {err:.4f}"
    assert s.monitor("max_speed") < V_TOL * np.sqrt(G * NY * DX)
    assert s.monitor("particles_outside") == 0
    assert s.monitor("mass") == m0          # fixed particle masses: exact
    assert report.n_surface == NX           # only the top row is free surface
    probe = s.monitor("pressure_probe", point=(0.5 * NX * DX, 5 * DX))
    assert probe == pytest.approx(RHO * G * (H - 5 * DX), rel=0.02)


def test_energy_monitors_of_the_still_tank():
    """At rest: no kinetic energy, and the potential energy of the block of height H and width
    W is rho g W H^2 / 2 exactly (cell-centred particles of mass rho dx^2, mean height H / 2).
    Settling changes it by a fraction of a particle layer's weight times dx."""
    s = _tank("full_inverse")
    W, H = NX * DX, NY * DX
    assert s.monitor("kinetic_energy") == 0.0
    assert s.monitor("potential_energy") == pytest.approx(RHO * G * W * H * H / 2, rel=1e-12)
    e0 = s.monitor("mechanical_energy")
    assert e0 == s.monitor("potential_energy")
    for _ in range(150):
        s.advance()
    layer = RHO * G * W * DX * DX      # one layer of particles lowered by dx
    assert abs(s.monitor("mechanical_energy") - e0) < 0.1 * layer
