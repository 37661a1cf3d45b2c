"""Assembly of the ring-track FE model: sparse stiffness, damping and mass by component.

Components are kept apart (rail, sleepers, clipped and unclipped fastenings, pads,
joints) so energy shares per mode and per forced response can be read off, and so
the frequency-domain solve can treat them differently: the steel parts carry a
hysteretic loss factor (complex stiffness), the discrete resilient elements carry the
published viscous dampers. Together that damping is non-proportional, and the
frequency-domain solve uses it as it is.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from solver_bridge.beam import (
    bar_section,
    offset_link,
    rigid_offset,
    timoshenko_beam,
)
from solver_bridge.ring_mesh import RingMesh, build_ring_mesh
from solver_bridge.schema import validate
from solver_bridge.track_parameters import TrackParameters

STEEL_PARTS = ("rail", "sleeper")
RESILIENT_PARTS = ("fastening_clipped", "fastening_unclipped", "pad", "joint")
ALL_PARTS = STEEL_PARTS + RESILIENT_PARTS
DOF_PER_NODE = 6


class _Triplets:
    """COO accumulator for one sparse matrix."""

    def __init__(self) -> None:
        self.rows: list[NDArray[np.int64]] = []
        self.cols: list[NDArray[np.int64]] = []
        self.vals: list[NDArray[np.float64]] = []

    def add(self, dofs: NDArray[np.int64], mat: NDArray[np.float64]) -> None:
        n = dofs.size
        self.rows.append(np.repeat(dofs, n))  # row-major: (i, j) -> dofs[i], dofs[j]
        self.cols.append(np.tile(dofs, n))
        self.vals.append(mat.ravel())

    def matrix(self, n: int) -> sp.csc_matrix:
        if not self.vals:
            return sp.csc_matrix((n, n))
        m = sp.coo_matrix(
            (np.concatenate(self.vals), (np.concatenate(self.rows), np.concatenate(self.cols))), shape=(n, n)
        ).tocsc()
        m.sum_duplicates()
        return m


def node_dofs(node: int) -> NDArray[np.int64]:
    return np.arange(DOF_PER_NODE * node, DOF_PER_NODE * node + DOF_PER_NODE, dtype=np.int64)


def _element_frame(p_a: NDArray[np.float64], p_b: NDArray[np.float64], up: NDArray[np.float64]) -> NDArray[np.float64]:
    ex = p_b - p_a
    length = float(np.linalg.norm(ex))
    ex = ex / length
    ez = up - np.dot(up, ex) * ex
    ez /= np.linalg.norm(ez)
    ey = np.array([ez[1] * ex[2] - ez[2] * ex[1], ez[2] * ex[0] - ez[0] * ex[2], ez[0] * ex[1] - ez[1] * ex[0]])
    return np.array([ex, ey, ez])


def _to_nodes(R_elem: NDArray[np.float64], F_a: NDArray[np.float64], F_b: NDArray[np.float64]) -> NDArray[np.float64]:
    """12x12 map from node-frame DOFs to element-frame DOFs."""
    T = np.zeros((12, 12))
    Ta = R_elem @ F_a.T
    Tb = R_elem @ F_b.T
    T[0:3, 0:3] = T[3:6, 3:6] = Ta
    T[6:9, 6:9] = T[9:12, 9:12] = Tb
    return T


@dataclass
class TrackModel:
    """The assembled ring track: mesh, parameters and sparse matrices by component.

    ``K[part]``, ``C[part]`` and ``M[part]`` are CSC matrices over all DOFs (6 per node,
    in node frames, SI: N/m, N/rad, N s/m, kg). Mass exists for the steel parts only.
    """

    params: TrackParameters
    mesh: RingMesh
    K: dict[str, sp.csc_matrix]
    C: dict[str, sp.csc_matrix]
    M: dict[str, sp.csc_matrix]
    ndof: int
    _cache: dict[str, object] = field(default_factory=dict, repr=False)

    # --- totals -------------------------------------------------------------------
    def stiffness(self) -> sp.csc_matrix:
        return sum((self.K[p] for p in ALL_PARTS), sp.csc_matrix((self.ndof, self.ndof))).tocsc()

    def steel_stiffness(self) -> sp.csc_matrix:
        return (self.K["rail"] + self.K["sleeper"]).tocsc()

    def resilient_stiffness(self) -> sp.csc_matrix:
        return sum((self.K[p] for p in RESILIENT_PARTS), sp.csc_matrix((self.ndof, self.ndof))).tocsc()

    def damping(self) -> sp.csc_matrix:
        return sum((self.C[p] for p in ALL_PARTS), sp.csc_matrix((self.ndof, self.ndof))).tocsc()

    def mass(self) -> sp.csc_matrix:
        return (self.M["rail"] + self.M["sleeper"]).tocsc()

    # --- points on the rail ---------------------------------------------------------
    def rail_point_offset(self, where: str) -> NDArray[np.float64]:
        """Offset from the rail centroid (node) to a named point of the section, m.

        ``head``: top of the head on the centre line; ``gauge``: the gauge face (inner
        side of the head, 8 mm below its top); ``neutral``: the centroid; ``foot``: the
        bottom of the foot.
        """
        r = self.params.rail
        z_node = rail_node_height_m(self.params)
        top = r.height_m - z_node
        if where == "head":
            return np.array([0.0, 0.0, top])
        if where == "gauge":
            return np.array([0.0, 0.5 * r.head_width_m, top - 0.008])
        if where == "neutral":
            return np.array([0.0, 0.0, r.centroid_height_m - z_node])
        if where == "foot":
            if self.mesh.n_rail_beams > 1:
                raise ValueError("with a flexible web the foot is on the foot beam's nodes, not the head's")
            return np.array([0.0, 0.0, -r.centroid_height_m])
        raise ValueError(f"unknown rail point {where!r}")

    def point_vector(self, node: int, offset_m: NDArray[np.float64], direction: NDArray[np.float64]) -> NDArray[np.float64]:
        """Dense vector b with b @ u = displacement of a point rigidly offset from ``node``
        along ``direction`` (both in the node frame). Also the load vector of a unit force
        there (reciprocity)."""
        b = np.zeros(self.ndof)
        b[node_dofs(node)] = np.asarray(direction, float) @ rigid_offset(np.asarray(offset_m, float))
        return b

    def rail_dofs(self, component: int) -> NDArray[np.int64]:
        """One DOF component (0..5) of every rail node, in arc order."""
        return DOF_PER_NODE * np.arange(self.mesh.n_rail_nodes) + component


def _axes(params: TrackParameters) -> tuple[float, float]:
    return params.material.youngs_modulus_pa, params.material.shear_modulus_pa


def rail_node_height_m(params: TrackParameters) -> float:
    """Height above the foot bottom of the rail nodes the wheels and hammer act on: the
    rail's centroid, or the head beam's with a flexible web."""
    if params.rail.flexible_web:
        from solver_bridge.rail_section import s7_split

        return s7_split().upper.centroid_height_m
    return params.rail.centroid_height_m


def _rail_beams(params: TrackParameters, mesh: RingMesh) -> list[tuple[NDArray[np.int64], tuple[float, ...], float]]:
    """(elements, beam section, node height above the foot bottom) per rail beam."""
    rail = params.rail
    if mesh.n_rail_beams == 1:
        sec = (rail.area_m2, rail.i_vertical_m4, rail.i_lateral_m4, rail.torsion_constant_m4, rail.shear_centre_offset_m)
        return [(mesh.rail_elements, sec, rail.centroid_height_m)]
    from solver_bridge.rail_section import s7_split

    split = s7_split()
    n_head = mesh.head_elements.shape[0]
    out = []
    for part, elems in ((split.upper, mesh.rail_elements[:n_head]), (split.lower, mesh.rail_elements[n_head:])):
        sec = (part.area_m2, part.i_vertical_m4, part.i_lateral_m4, part.torsion_constant_m4, part.shear_centre_offset_m)
        out.append((elems, sec, part.centroid_height_m))
    return out


@functools.lru_cache(maxsize=2)
def assembled(params: TrackParameters) -> TrackModel:
    """The model of ``params``, assembled once per process (parameters are frozen and
    hashable). A rolling run, an effect sweep and ``simulate`` each needed the model of
    the same track again (about 2 s apiece); the matrices are never changed in place,
    so runs can share one."""
    return assemble(params)


def assemble(params: TrackParameters) -> TrackModel:
    """Build the ring track model from validated parameters."""
    validate(params)
    mesh = build_ring_mesh(params)
    n = mesh.n_nodes * DOF_PER_NODE
    mat, rail, slp = params.material, params.rail, params.sleeper
    E, G = _axes(params)
    up = np.array([0.0, 0.0, 1.0])
    K = {p: _Triplets() for p in ALL_PARTS}
    C = {p: _Triplets() for p in ALL_PARTS}
    M = {p: _Triplets() for p in STEEL_PARTS}

    # rail: local y lateral, z vertical -> I_y is the vertical-bending second moment
    beam = functools.lru_cache(maxsize=None)(timoshenko_beam)  # the ring repeats few element lengths
    beams = _rail_beams(params, mesh)
    for elems, (area, i_v, i_l, j_t, e_sc), _ in beams:
        for a, b in elems:
            R = _element_frame(mesh.positions[a], mesh.positions[b], up)
            L = float(np.linalg.norm(mesh.positions[b] - mesh.positions[a]))
            ke, me = beam(
                L, E, G, mat.density_kg_m3, area, i_v, i_l, j_t, rail.shear_coeff_lateral,
                rail.shear_coeff_vertical, e_sc,
            )
            T = _to_nodes(R, mesh.frames[a], mesh.frames[b])
            dofs = np.concatenate([node_dofs(a), node_dofs(b)])
            K["rail"].add(dofs, T.T @ ke @ T)
            M["rail"].add(dofs, T.T @ me @ T)
    if mesh.n_rail_beams == 2:
        _add_web(K["rail"], params, mesh)

    # sleepers: element x radial, y along the rail (width b), z vertical (height h)
    b_w, h = slp.width_m, slp.height_m
    sec = bar_section(b_w, h, slp.wall_thickness_m, mat.poisson_ratio)
    for a, b in mesh.sleeper_elements:
        R = _element_frame(mesh.positions[a], mesh.positions[b], up)
        L = float(np.linalg.norm(mesh.positions[b] - mesh.positions[a]))
        # element y is along the rail: i_vertical (about y) is the sleeper's vertical bending
        ke, me = beam(L, E, G, mat.density_kg_m3, sec.area_m2, sec.i_vertical_m4, sec.i_horizontal_m4,
                      sec.torsion_m4, sec.kappa_horizontal, sec.kappa_vertical)
        T = _to_nodes(R, mesh.frames[a], mesh.frames[b])
        dofs = np.concatenate([node_dofs(a), node_dofs(b)])
        K["sleeper"].add(dofs, T.T @ ke @ T)
        M["sleeper"].add(dofs, T.T @ me @ T)

    # fastenings: rail foot point to sleeper top point, footprint rotational stiffness
    _, _, z_seat_node = beams[-1]
    foot = np.array([0.0, 0.0, -z_seat_node])
    top = np.array([0.0, 0.0, 0.5 * h])
    B = offset_link(foot, top)
    w_f, a_p = rail.foot_width_m, params.fastening.pad_length_m

    def footprint(kx: float, ky: float, kz: float, roll: float) -> NDArray[np.float64]:
        return np.array([kx, ky, kz, roll * kz * w_f**2 / 12.0, kz * a_p**2 / 12.0, (kx * w_f**2 + ky * a_p**2) / 12.0])

    for j in range(params.layout.n_sleepers):
        sd = params.fastening.clipped if mesh.clipped[j] else params.fastening.unclipped
        part = "fastening_clipped" if mesh.clipped[j] else "fastening_unclipped"
        roll = params.fastening.clamp_roll_factor if mesh.clipped[j] else 1.0
        dofs = np.concatenate([node_dofs(int(mesh.rail_seat_node_at_sleeper[j])), node_dofs(int(mesh.seat_node_at_sleeper[j]))])
        K[part].add(dofs, B.T @ np.diag(footprint(*sd.k, roll)) @ B)
        C[part].add(dofs, B.T @ np.diag(footprint(*sd.c, roll)) @ B)

    # pads: grounded at the sleeper bottom, spread along the sleeper by tributary length;
    # across the sleeper's width they resist its roll (rotation about its own axis)
    bottom = np.array([0.0, 0.0, -0.5 * h])
    Pb = np.vstack([rigid_offset(bottom), np.hstack([np.zeros((3, 3)), np.eye(3)])])
    pad = params.pad.spring
    for j in range(params.layout.n_sleepers):
        for node, wgt in zip(mesh.sleeper_nodes[j], mesh.sleeper_node_weights):
            kx, ky, kz = (wgt * v for v in pad.k)
            cx, cy, cz = (wgt * v for v in pad.c)
            # node frame x is along the rail: roll of the sleeper is rotation about node y
            kd = np.array([kx, ky, kz, 0.0, kz * b_w**2 / 12.0, kx * b_w**2 / 12.0])
            cd = np.array([cx, cy, cz, 0.0, cz * b_w**2 / 12.0, cx * b_w**2 / 12.0])
            dofs = node_dofs(int(node))
            K["pad"].add(dofs, Pb.T @ np.diag(kd) @ Pb)
            C["pad"].add(dofs, Pb.T @ np.diag(cd) @ Pb)

    # rail joints: 6-DOF spring-damper between the coincident section ends
    jp = params.joints
    kj = np.array([
        jp.axial_n_per_m, jp.shear_lateral_n_per_m, jp.shear_vertical_n_per_m,
        jp.torsion_nm_per_rad, jp.bending_vertical_nm_per_rad, jp.bending_lateral_nm_per_rad,
    ])
    # the spring acts at the rail's centroid (from the head beam's nodes with a flexible web)
    z_c = np.array([0.0, 0.0, rail.centroid_height_m - rail_node_height_m(params)])
    Bj = offset_link(z_c, z_c)
    for a, b in mesh.joints:
        dofs = np.concatenate([node_dofs(int(a)), node_dofs(int(b))])
        K["joint"].add(dofs, Bj.T @ np.diag(kj) @ Bj)
        C["joint"].add(dofs, Bj.T @ np.diag(kj * jp.damping_ratio_to_stiffness_s) @ Bj)

    return TrackModel(
        params=params,
        mesh=mesh,
        K={p: K[p].matrix(n) for p in ALL_PARTS},
        C={p: C[p].matrix(n) for p in ALL_PARTS},
        M={p: M[p].matrix(n) for p in STEEL_PARTS},
        ndof=n,
    )


def _add_web(K: _Triplets, params: TrackParameters, mesh: RingMesh) -> None:
    """The web between the head and foot beams, station by station, over its share of rail.

    In the vertical plane the two halves of the web meet at the cut: a stiff tie of the
    cut point's x and z (plane sections, so the pair bends vertically as the whole rail).
    Laterally and in twist the web is a plate strip in cylindrical bending between the
    head's web root and the foot's (an Euler beam along z of length h, EI = D * length,
    D = E t^3 / 12 (1 - nu^2)): the head sways and rolls on it. Relative yaw is free:
    the two beams' different lateral bending is the rail's warping.
    """
    from solver_bridge.rail_section import s7_split

    split = s7_split()
    mat = params.material
    n = mesh.n_rail_nodes
    trib = np.zeros(n)
    for a, b in mesh.head_elements:
        half = 0.5 * float(np.linalg.norm(mesh.positions[b] - mesh.positions[a]))
        trib[a] += half
        trib[b] += half
    z_u, z_l = split.upper.centroid_height_m, split.lower.centroid_height_m
    h = split.web_top_m - split.web_bottom_m
    t = split.web_thickness_m
    d_plate = mat.youngs_modulus_pa * t**3 / (12.0 * (1.0 - mat.poisson_ratio**2))
    tie = offset_link(np.array([0.0, 0.0, split.cut_height_m - z_u]), np.array([0.0, 0.0, split.cut_height_m - z_l]))
    tie = tie[[0, 2]]
    # plate-strip DOFs (v_bottom, s_bottom, v_top, s_top), s = dv/dz = -theta_x
    P = np.zeros((4, 2 * DOF_PER_NODE))
    P[0, DOF_PER_NODE:] = rigid_offset(np.array([0.0, 0.0, split.web_bottom_m - z_l]))[1]
    P[1, DOF_PER_NODE + 3] = -1.0
    P[2, :DOF_PER_NODE] = rigid_offset(np.array([0.0, 0.0, split.web_top_m - z_u]))[1]
    P[3, 3] = -1.0
    unit = np.array([[12.0, 6 * h, -12.0, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                     [-12.0, -6 * h, 12.0, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]]) / h**3
    for i in range(n):
        dofs = np.concatenate([node_dofs(i), node_dofs(i + n)])
        # the tie: 100 times the web's own compression stiffness, rigid beside everything it joins
        k_tie = 100.0 * mat.youngs_modulus_pa * t * trib[i] / h
        K.add(dofs, k_tie * tie.T @ tie)
        K.add(dofs, P.T @ (d_plate * trib[i] * unit) @ P)
