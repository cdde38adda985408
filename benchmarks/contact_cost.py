"""Contact cost per structure step against the number of contact (surface) particles.

A 2D stack of 1 m x 0.1 m members pressed 0.2 spacing into a floor plane and into each
other (so the pair search finds contacts), at shrinking spacings; per structure step the
stepper moves the contact particles (MemberKinematics.update, eqs 28-29) and evaluates the
contact (ContactModel.evaluate: binning, two kernel passes, lumping).  Prints a table.

    python benchmarks/contact_cost.py
"""
from __future__ import annotations

import time

import numpy as np

from structure_solver.contact.model import ContactModel
from structure_solver.contact.params import ContactParams, PlaneParams
from structure_solver.model import build_frame_model
from structure_solver.params import (MaterialParams, MemberParams, NodeParams, SectionParams,
                                     StructureParams, SupportParams)


def stack(n_members: int, spacing: float) -> StructureParams:
    """n horizontal members 1 m long, 0.1 m deep, stacked to overlap by 0.2 spacing."""
    nodes, members = [], []
    for k in range(n_members):
        y = 0.05 + (0.1 - 0.2 * spacing) * k
        nodes += [NodeParams(id=2 * k + 1, x=(0.0, y)), NodeParams(id=2 * k + 2, x=(1.0, y))]
        members.append(MemberParams(id=k + 1, nodes=(2 * k + 1, 2 * k + 2), section="s",
                                    material="wood", subsets=5))
    return StructureParams(
        materials=(MaterialParams(name="wood", E=1e10, rho=600.0),),
        sections=(SectionParams(name="s", shape="rectangle", width=0.1, depth=1.0),),
        nodes=tuple(nodes), members=tuple(members),
        supports=tuple(SupportParams(node=n.id, fix=("all",)) for n in nodes))


def measure(n_members: int, spacing: float, repeats: int = 30):
    model = build_frame_model(stack(n_members, spacing), 2)
    c = ContactModel(ContactParams(spacing=spacing, planes=(
        PlaneParams(point=(0.0, 0.2 * spacing), normal=(0.0, 1.0)),)), model, None, dt=1e-4)
    kin = c.kinematics()
    disp = np.zeros((model.n_nodes, 6))
    vel = np.zeros((model.n_nodes, 6))
    vel[:, 1] = -0.01
    _, v = kin.update(disp, vel)
    res = c.evaluate(kin.positions(), v, model.nodes)          # compile / warm
    t0 = time.perf_counter()
    for _ in range(repeats):
        _, v = kin.update(disp, vel)
        res = c.evaluate(kin.positions(), v, model.nodes)
    dt = (time.perf_counter() - t0) / repeats
    return c.particles.n, res.stats.touching, dt


def main():
    print(f"{'members':>7} {'spacing [m]':>11} {'surface particles':>17} {'touching':>8} "
          f"{'ms / step':>9} {'us / particle':>13}")
    for n_members, spacing in ((2, 0.02), (4, 0.01), (8, 0.005), (16, 0.0025), (32, 0.00125),
                               (32, 0.000625)):
        n, touching, dt = measure(n_members, spacing)
        print(f"{n_members:7d} {spacing:11.6f} {n:17d} {touching:8d} {1e3 * dt:9.3f} "
              f"{1e6 * dt / n:13.3f}")


if __name__ == "__main__":
    main()
