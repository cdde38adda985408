"""The frame model every beam solver builds from ``StructureParams``: nodes, elements, properties.

Each member A-B is split into ``2 * subsets`` elements of equal length (ASI-Gauss: two
elements per subset).  Node rows: the declared ``[[structure.nodes]]`` first, in their order,
then each member's interior nodes from A to B, member by member.  Element rows: member by
member, from end A to end B.

Local axes of an element: local x from node A to node B.

* 3D: the orientation vector ``v`` (``members.orientation``; default global z, or global y
  for a member parallel to global z, i.e. with ``|e_x x e_z| < 1e-6``) lies in the local x-y
  plane: ``e_z = (e_x x v)/|e_x x v|``, ``e_y = e_z x e_x``.  A horizontal member thus has
  local y = global z (up) and a vertical member has local y = global y.
* 2D (plane frame in x-y): local z = global z, ``e_y = e_z x e_x`` (in plane); the DOFs uz, rx,
  ry of every node are fixed.  ``members.orientation`` must not be given.

``element_vecxy`` stores the unit local y of the reference configuration.  ``node_body`` and
``element_body`` give each node's and element's free body (``[[structure.bodies]]``, index
into ``body_names``; -1 for the supported frame), so that contact and monitors group by body.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .params import (DOFS, LoadParams, StructureParams, check_bodies, check_dof_in_plane,
                     check_member_references)
from .sections import section_properties

_OUT_OF_PLANE = (2, 3, 4)        # uz, rx, ry in a 2D plane frame
_PARALLEL_TOL = 1e-6


def time_factor(load: LoadParams, t: float) -> float:
    """g(t) of a ``[[structure.loads]]`` entry (see ``LoadParams.time_function``)."""
    kind = load.time_function
    if kind == "constant":
        return 1.0
    if kind == "ramp":
        return min(max(t / load.duration, 0.0), 1.0)
    if kind == "impulse":
        return 1.0 if 0.0 <= t < load.duration else 0.0
    if kind == "table":            # linear, held constant outside the table
        return float(np.interp(t, load.times, load.values))
    raise ValueError(f"structure.loads.time_function: {kind!r} is not one of "
                     f"['constant', 'ramp', 'impulse', 'table']")


@dataclass(frozen=True, kw_only=True)
class FrameModel:
    """Discretised frame; arrays per node ``(n_nodes, ...)`` or per element ``(n_elem, ...)``."""
    dimension: int
    nodes: np.ndarray
    node_ids: np.ndarray
    elements: np.ndarray
    element_member: np.ndarray
    element_position: np.ndarray
    element_vecxy: np.ndarray
    A: np.ndarray
    Iy: np.ndarray
    Iz: np.ndarray
    J: np.ndarray
    Asy: np.ndarray
    Asz: np.ndarray
    Zpy: np.ndarray
    Zpz: np.ndarray
    E: np.ndarray
    G: np.ndarray
    rho: np.ndarray
    yield_stress: np.ndarray
    fracture_strain: np.ndarray
    width_y: np.ndarray
    width_z: np.ndarray
    fixed: np.ndarray
    point_mass: np.ndarray
    # per member, in [[structure.members]] order
    member_ids: np.ndarray                 # (n_members,) user ids
    member_end_rows: np.ndarray            # (n_members, 2) node rows of ends A, B
    member_has_particles: np.ndarray       # (n_members,) bool, members.particles
    loads: tuple[LoadParams, ...] = ()
    load_rows: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    # free bodies ([[structure.bodies]]): index into body_names, -1 where not in a body
    body_names: tuple[str, ...] = ()
    node_body: np.ndarray | None = None      # (n_nodes,) int; None: no body (all -1)
    element_body: np.ndarray | None = None   # (n_elem,) int

    def __post_init__(self):
        for name, n in (("node_body", self.nodes.shape[0]),
                        ("element_body", self.elements.shape[0])):
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.full(n, -1, dtype=np.int64))

    @property
    def n_nodes(self) -> int:
        return self.nodes.shape[0]

    @property
    def n_elements(self) -> int:
        return self.elements.shape[0]

    def node_row(self, user_id: int) -> int:
        """Row in ``nodes`` of the declared node with id ``user_id``."""
        hit = np.flatnonzero(self.node_ids == user_id)
        if hit.size == 0:
            raise ValueError(f"structure.nodes: node id {user_id} does not exist; "
                             f"declared ids {self.node_ids.tolist()}")
        return int(hit[0])

    def member_elements(self, member_id: int) -> np.ndarray:
        """Element rows of member ``member_id`` from end A to end B."""
        return np.flatnonzero(self.element_member == member_id)

    def external_loads(self, t: float) -> np.ndarray:
        """(n_nodes, 6) scene loads ``[[structure.loads]]`` at time ``t``."""
        out = np.zeros((self.n_nodes, 6))
        for load, row in zip(self.loads, self.load_rows):
            out[row, DOFS.index(load.dof)] += load.value * time_factor(load, t)
        return out

    def element_lengths(self) -> np.ndarray:
        """(n_elem,) reference lengths."""
        d = self.nodes[self.elements[:, 1]] - self.nodes[self.elements[:, 0]]
        return np.linalg.norm(d, axis=1)

    def element_triads(self, nodes_current=None) -> np.ndarray:
        """(n_elem, 3, 3) rows = local x, y, z unit vectors.

        Reference configuration when ``nodes_current`` is None; otherwise the current chord
        with the reference ``element_vecxy`` re-orthogonalised against it (no twist: solvers
        with rotational state report their own co-rotated triads).
        """
        x = self.nodes if nodes_current is None else np.asarray(nodes_current, dtype=float)
        ex = x[self.elements[:, 1]] - x[self.elements[:, 0]]
        ex /= np.linalg.norm(ex, axis=1)[:, None]
        ey = self.element_vecxy - np.einsum("ij,ij->i", self.element_vecxy, ex)[:, None] * ex
        ey /= np.linalg.norm(ey, axis=1)[:, None]
        ez = np.cross(ex, ey)
        return np.stack([ex, ey, ez], axis=1)


def _node_coordinates(params: StructureParams, dimension: int) -> np.ndarray:
    X = np.zeros((len(params.nodes), 3))
    for k, node in enumerate(params.nodes):
        x = tuple(float(c) for c in node.x)
        if len(x) not in (dimension, 3) or (dimension == 3 and len(x) != 3):
            raise ValueError(f"structure.nodes[{k}].x: node {node.id} has {len(x)} coordinates; "
                             f"expected {dimension}")
        if dimension == 2 and len(x) == 3 and x[2] != 0.0:
            raise ValueError(f"structure.nodes[{k}].x: node {node.id} has z = {x[2]} in a 2D "
                             f"scene (plane frames lie in z = 0)")
        X[k, :len(x)] = x
    return X


def _local_y(k: int, member, ex: np.ndarray, dimension: int) -> np.ndarray:
    """Unit local y of member k (see the module docstring)."""
    if dimension == 2:
        if member.orientation is not None:
            raise ValueError(f"structure.members[{k}].orientation: member {member.id}: not used "
                             f"in 2D scenes (local z is global z); remove it")
        return np.cross([0.0, 0.0, 1.0], ex)
    if member.orientation is not None:
        v = np.asarray(member.orientation, dtype=float)
        if v.shape != (3,):
            raise ValueError(f"structure.members[{k}].orientation: member {member.id}: expected "
                             f"3 components, got {v.size}")
        given = True
    else:
        v = np.array([0.0, 0.0, 1.0])
        given = False
        if np.linalg.norm(np.cross(ex, v)) < _PARALLEL_TOL:
            v = np.array([0.0, 1.0, 0.0])
    nv = np.linalg.norm(v)
    if nv == 0.0 or np.linalg.norm(np.cross(ex, v)) < _PARALLEL_TOL * nv:
        what = f"{tuple(v.tolist())}" if given else "the default"
        raise ValueError(f"structure.members[{k}].orientation: member {member.id}: {what} is "
                         f"parallel to the member axis {tuple(np.round(ex, 6).tolist())}; give "
                         f"a vector in the local x-y plane not along the member")
    ez = np.cross(ex, v)
    ez /= np.linalg.norm(ez)
    return np.cross(ez, ex)


def build_frame_model(params: StructureParams, dimension: int) -> FrameModel:
    """Discretise ``params`` into a ``FrameModel`` (``dimension`` 2 or 3)."""
    if dimension not in (2, 3):
        raise ValueError(f"scene.dimension: {dimension} is not allowed; choose 2 or 3")
    X_decl = _node_coordinates(params, dimension)
    node_ids = np.array([n.id for n in params.nodes], dtype=np.int64)
    row_of = {int(i): r for r, i in enumerate(node_ids)}
    if len(row_of) != len(node_ids):
        raise ValueError("structure.nodes: duplicate node ids")
    mats = {m.name: m for m in params.materials}
    secs = {s.name: (section_properties(s, k), k) for k, s in enumerate(params.sections)}

    coords, elems, emember, epos, evecxy, eprops = [X_decl], [], [], [], [], []
    n_rows = len(params.nodes)
    member_ids = [m.id for m in params.members]
    if len(set(member_ids)) != len(member_ids):
        dup = sorted({i for i in member_ids if member_ids.count(i) > 1})
        raise ValueError(f"structure.members: duplicate member ids {dup}")
    end_rows = np.zeros((len(params.members), 2), dtype=np.int64)
    for k, mem in enumerate(params.members):
        try:
            check_member_references(params, k, mem)
        except ValueError as e:
            raise ValueError(f"structure.{e}") from None
        if mem.subsets < 1:
            raise ValueError(f"structure.members[{k}].subsets: {mem.subsets} must be >= 1")
        ra, rb = row_of[mem.nodes[0]], row_of[mem.nodes[1]]
        end_rows[k] = ra, rb
        xa, xb = X_decl[ra], X_decl[rb]
        length = np.linalg.norm(xb - xa)
        scale = max(np.abs(X_decl).max(), 1.0)
        if length <= 1e-12 * scale:
            raise ValueError(f"structure.members[{k}].nodes: member {mem.id} has zero length "
                             f"(nodes {mem.nodes[0]} and {mem.nodes[1]} coincide at "
                             f"{tuple(xa[:dimension].tolist())})")
        ex = (xb - xa) / length
        ey = _local_y(k, mem, ex, dimension)
        n_el = 2 * mem.subsets
        interior = xa + np.arange(1, n_el)[:, None] / n_el * (xb - xa)
        rows = np.concatenate([[ra], n_rows + np.arange(n_el - 1), [rb]])
        n_rows += n_el - 1
        coords.append(interior)
        elems.append(np.stack([rows[:-1], rows[1:]], axis=1))
        emember.append(np.full(n_el, mem.id))
        epos.append(np.arange(n_el))
        evecxy.append(np.tile(ey, (n_el, 1)))
        sec, sk = secs[mem.section]
        mat = mats[mem.material]
        if params.plasticity and not (np.isfinite(sec.Zpy) and np.isfinite(sec.Zpz)):
            raise ValueError(f"structure.sections[{sk}].Zpy: section {mem.section!r} (member "
                             f"{mem.id}) needs Zpy and Zpz for plasticity")
        eprops.append(dict(
            A=sec.A, Iy=sec.Iy, Iz=sec.Iz, J=sec.J, Asy=sec.Asy, Asz=sec.Asz, Zpy=sec.Zpy,
            Zpz=sec.Zpz, E=mat.E, G=mat.E / (2.0 * (1.0 + mat.nu)), rho=mat.rho,
            yield_stress=np.nan if mat.yield_stress is None else mat.yield_stress,
            fracture_strain=np.nan if mat.fracture_strain is None else mat.fracture_strain,
            width_y=sec.width_y, width_z=sec.width_z, n=n_el))
    if not params.members:
        raise ValueError("structure.members: the frame has no members")

    nodes = np.concatenate(coords, axis=0)
    per_elem = {name: np.concatenate([np.full(p["n"], float(p[name])) for p in eprops])
                for name in eprops[0] if name != "n"}

    fixed = np.zeros((nodes.shape[0], 6), dtype=bool)
    if dimension == 2:
        fixed[:, _OUT_OF_PLANE] = True
    for k, sup in enumerate(params.supports):
        if sup.node not in row_of:
            raise ValueError(f"structure.supports[{k}].node: node {sup.node} does not exist")
        for d in sup.fix:
            if d == "all":
                fixed[row_of[sup.node], :] = True
            elif d in DOFS:
                fixed[row_of[sup.node], DOFS.index(d)] = True
            else:
                raise ValueError(f"structure.supports[{k}].fix: {d!r} is not a DOF; use any of "
                                 f"{list(DOFS)} or 'all'")
    point_mass = np.zeros(nodes.shape[0])
    for k, pm in enumerate(params.point_masses):
        if pm.node not in row_of:
            raise ValueError(f"structure.point_masses[{k}].node: node {pm.node} does not exist")
        point_mass[row_of[pm.node]] += pm.mass
    load_rows = []
    for k, load in enumerate(params.loads):
        if load.node not in row_of:
            raise ValueError(f"structure.loads[{k}].node: node {load.node} does not exist")
        try:
            check_dof_in_plane(load.dof, dimension)
        except ValueError as e:
            raise ValueError(f"structure.loads[{k}].dof: {e}") from None
        time_factor(load, 0.0)
        load_rows.append(row_of[load.node])
    try:
        check_bodies(params)
    except ValueError as e:
        raise ValueError(f"structure.{e}") from None
    element_member = np.concatenate(emember).astype(np.int64)
    elements = np.concatenate(elems).astype(np.int64)
    element_body = np.full(element_member.size, -1, dtype=np.int64)
    for b, body in enumerate(params.bodies):
        element_body[np.isin(element_member, body.members)] = b
    node_body = np.full(nodes.shape[0], -1, dtype=np.int64)
    node_body[elements.reshape(-1)] = np.repeat(element_body, 2)

    return FrameModel(
        dimension=dimension, nodes=nodes, node_ids=node_ids,
        elements=elements, element_member=element_member,
        element_position=np.concatenate(epos).astype(np.int64),
        element_vecxy=np.concatenate(evecxy), fixed=fixed, point_mass=point_mass,
        member_ids=np.array([m.id for m in params.members], dtype=np.int64),
        member_end_rows=end_rows,
        member_has_particles=np.array([m.particles for m in params.members], dtype=bool),
        loads=tuple(params.loads), load_rows=np.array(load_rows, dtype=np.int64),
        body_names=tuple(b.name for b in params.bodies), node_body=node_body,
        element_body=element_body, **per_elem)
