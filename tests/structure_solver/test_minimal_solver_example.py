"""The README example ``docs/examples/minimal_beam_solver.py`` runs, loaded the way a scene
loads it (``solver = "docs.examples.minimal_beam_solver:MinimalBeamSolver"``).

Scene: paper case 2 in air (METHOD.md section 4), square 5 cm, E 2.30e11 Pa, nu 0.25,
rho 7800 kg/m^3, 12 elements, L such that Euler-Bernoulli gives 7.26 Hz (about 2.46 m).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from signal_fit import first_frequency, kicked_tip_history

from structure_solver.interface import BeamSolver, solver_class
from structure_solver.params import (MaterialParams, MemberParams, NodeParams, SectionParams,
                                     StructureParams, SupportParams)

ROOT = Path(__file__).resolve().parents[2]
TARGET = "docs.examples.minimal_beam_solver:MinimalBeamSolver"
E, NU, RHO, B = 2.30e11, 0.25, 7800.0, 0.05
AREA, INERTIA = B * B, B ** 4 / 12.0
BETA1 = 1.875104                                   # METHOD.md section 5
LENGTH = np.sqrt(BETA1 ** 2 / (2.0 * np.pi * 7.26) * np.sqrt(E * INERTIA / (RHO * AREA)))


@pytest.fixture
def minimal_class(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT))
    cls = solver_class(TARGET)
    assert issubclass(cls, BeamSolver)
    return cls


def cantilever(dimension: int) -> StructureParams:
    return StructureParams(
        geometric_nonlinearity=False,
        materials=(MaterialParams(name="steel", E=E, nu=NU, rho=RHO),),
        sections=(SectionParams(name="sq", shape="square", width=B),),
        nodes=(NodeParams(id=1, x=(0.0,) * dimension),
               NodeParams(id=2, x=(LENGTH,) + (0.0,) * (dimension - 1))),
        members=(MemberParams(id=1, nodes=(1, 2), section="sq", material="steel", subsets=6),),
        supports=(SupportParams(node=1, fix=("all",)),))




@pytest.mark.parametrize("dimension", [2, 3])
def test_minimal_solver_first_frequency(minimal_class, dimension):
    """Free vibration after a short tip impulse.  Tolerance 1 %: 12 lumped-mass cubic
    elements are 0.32 % low (OpenSees eigen of the same mesh: 7.2246 vs 7.2476 Hz);
    Newmark average acceleration at w dt = 0.023 elongates the period by 4e-5."""
    dt = 5e-4
    s = minimal_class(params=cantilever(dimension), dimension=dimension,
                      gravity=(0.0,) * dimension, dt=dt)
    u = kicked_tip_history(s, dt=dt)
    f_eb = BETA1 ** 2 / (2.0 * np.pi * LENGTH ** 2) * np.sqrt(E * INERTIA / (RHO * AREA))
    assert first_frequency(dt, u) == pytest.approx(f_eb, rel=0.01)


def test_minimal_solver_static_tip_load(minimal_class):
    """One step of dt = 1e4 s >> the period is static: P L^3 / 3EI, which cubic elements
    reproduce exactly at the nodes (tolerance 1e-6: the inertia term is (w dt)^-2 ~ 1e-17)."""
    s = minimal_class(params=cantilever(3), dimension=3, gravity=(0.0, 0.0, 0.0), dt=1e4)
    tip = s.model.node_row(2)
    ext = np.zeros((s.nodes.shape[0], 6))
    ext[tip, 2] = -1.0e3
    s.step(1e4, ext)
    assert s.displacements()[tip, 2] == pytest.approx(-1e3 * LENGTH ** 3 / (3 * E * INERTIA),
                                                      rel=1e-6)
    s.revert()
    assert np.all(s.displacements() == 0.0)


def test_readme_section_shows_the_tested_example():
    """The code listing in docs/writing_a_beam_solver.md is the file this test module runs."""
    doc = (ROOT / "docs" / "writing_a_beam_solver.md").read_text()
    code = (ROOT / "docs" / "examples" / "minimal_beam_solver.py").read_text().rstrip("\n")
    assert f"```python\n{code}\n```" in doc


def test_minimal_solver_state_round_trip(minimal_class):
    """The example's state()/load_state(): a fresh solver loaded from a state repeats the
    next steps bit for bit (what a restart needs, docs/writing_a_beam_solver.md)."""
    dt = 5e-4
    make = lambda: minimal_class(params=cantilever(2), dimension=2, gravity=(0.0, 0.0), dt=dt)
    a, b = make(), make()
    kicked_tip_history(a, dt=dt, steps=10)
    b.load_state(a.state())
    assert minimal_class.supports_state()
    ext = np.zeros((a.nodes.shape[0], 6))
    ext[a.model.node_row(2), 1] = 50.0
    for k in range(11, 21):
        for s in (a, b):
            s.step(k * dt, ext)
            s.commit()
    assert np.array_equal(a.displacements(), b.displacements())
    assert np.array_equal(a.velocities(), b.velocities())
