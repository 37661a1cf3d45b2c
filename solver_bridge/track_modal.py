"""Modal reduction of the ring track for time integration.

The rolling simulation needs the track's response at points that move along the rail,
to 10 kHz, for seconds of simulated time. The reduction keeps the track's eigenmodes
(Craig-Bampton, :mod:`solver_bridge.modes`) up to ``modal_fmax_hz`` whose kinetic
energy in the rail is at least ``rail_share_min`` (sleeper-internal modes that barely
move the rail cannot be excited by, or seen at, the rail head), stores only their rail
rows, and interpolates them to any arc position with the beam's own shape functions.

Damping: each mode gets the diagonal of the modal damping matrix (discrete dampers of
fastenings, pads and joints) plus the steel loss factor as an equivalent viscous
damper at the mode's frequency. The off-diagonal (non-proportional) coupling is
dropped in :func:`modal_receptance`; the basis also keeps the whole modal damping
matrix and the residual static flexibility of the modes above ``modal_fmax_hz`` at the
rail, from which :mod:`solver_bridge.damped_modes` gives the damped (complex) modes and
a receptance within about 1 dB of the direct solve (bench/modal_track.py); the rolling
kernel steps those with ``simulation.coupled_damping`` (:mod:`solver_bridge.damped_kernel`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from solver_bridge.beam import rigid_offset
from solver_bridge.modes import MODEL_VERSION, cache_dir, config_hash, craig_bampton_modes
from solver_bridge.track_model import DOF_PER_NODE, TrackModel
from solver_bridge.track_parameters import TrackParameters

_BASIS_VERSION = "modal-basis-4"  # 2: rows at the resilient DOFs for reanalysis; 3: damping matrix, residual; 4: residual at every head node
RESIDUAL_BAND = 10  # head nodes either side whose residual flexibility is kept (a span and more)


@dataclass(frozen=True)
class ModalTrack:
    """Kept track modes: angular frequencies (rad/s), damping ratios, and the mass-
    normalised rail shapes, ``rail_shapes[node, dof, mode]`` (dof 0..5: u, v, w, rx,
    ry, rz in the node frame)."""

    omega: NDArray[np.float64]
    zeta: NDArray[np.float64]
    rail_shapes: NDArray[np.float64]
    rail_arc_m: NDArray[np.float64]
    elem_nodes: NDArray[np.int64]  # (n_elem, 2) rail element end nodes, arc order
    elem_start_m: NDArray[np.float64]  # (n_elem,) arc of each element's first node
    elem_length_m: NDArray[np.float64]
    head_height_m: float  # rail head top above the centroid
    circumference_m: float
    n_modes_total: int  # modes below modal_fmax before the rail-share selection
    # rows of the mass-normalised shapes at every DOF a pad or fastening touches, so a
    # change of those parts can be re-analysed in modal space (solver_bridge.reanalysis)
    resilient_dofs: NDArray[np.int64] | None = None
    resilient_shapes: NDArray[np.float64] | None = None  # (len(resilient_dofs), n_modes)
    # the whole modal damping matrix (n_modes, n_modes), N s/m per unit modal mass: the
    # dampers' phi^T C phi plus the steel's loss as a viscous damper at each mode's own
    # frequency on the diagonal (its diagonal is 2 zeta omega). None for a track changed
    # after the basis was built (reanalysis, a gap effect's damping scale).
    damping_matrix: NDArray[np.float64] | None = None
    # static flexibility (m/N, rad/N m) of every mode above modal_fmax at the head nodes:
    # residual[p, RESIDUAL_BAND + j] is the 6x6 block between the p-th head node in arc
    # order (head_node_order) and the one j places on, |j| <= RESIDUAL_BAND
    residual: NDArray[np.float64] | None = None

    @property
    def n_modes(self) -> int:
        return int(self.omega.size)

    def element_at(self, arc_m: float) -> tuple[int, float]:
        """Element index and local coordinate xi in [0, 1) at an arc position."""
        s = float(np.mod(arc_m, self.circumference_m))
        e = int(np.searchsorted(self.elem_start_m, s, side="right") - 1)
        e = min(max(e, 0), self.elem_start_m.size - 1)
        xi = (s - self.elem_start_m[e]) / self.elem_length_m[e]
        return e, float(min(max(xi, 0.0), 1.0))

    def head_shape(self, arc_m: float) -> NDArray[np.float64]:
        """(3, n_modes): x, y, z displacement of the rail-head top at ``arc_m`` per mode."""
        e, xi = self.element_at(arc_m)
        w = head_weights(xi, float(self.elem_length_m[e]), self.head_height_m)
        a, b = self.elem_nodes[e]
        return w[:, :6] @ self.rail_shapes[a] + w[:, 6:] @ self.rail_shapes[b]


def head_weights(xi: float, length_m: float, head_m: float) -> NDArray[np.float64]:
    """(3, 12) map from the two end nodes' 6 DOFs to the head-top displacement inside an
    element: Hermite cubics for the bending deflections (w with dw/dx = -ry, v with
    dv/dx = rz), linear for u and the twist; the head point adds h*ry to x and -h*rx
    to y (a rigid offset h above the centroid)."""
    L = length_m
    n1 = 1 - 3 * xi**2 + 2 * xi**3
    n2 = L * (xi - 2 * xi**2 + xi**3)
    n3 = 3 * xi**2 - 2 * xi**3
    n4 = L * (-(xi**2) + xi**3)
    d1 = (-6 * xi + 6 * xi**2) / L
    d2 = 1 - 4 * xi + 3 * xi**2
    d3 = (6 * xi - 6 * xi**2) / L
    d4 = -2 * xi + 3 * xi**2
    la, lb = 1 - xi, xi
    W = np.zeros((3, 12))
    # z: w = n1 wa + n2 (dw/dx)a + ..., (dw/dx) = -ry
    W[2, 2], W[2, 4], W[2, 8], W[2, 10] = n1, -n2, n3, -n4
    # y: v with dv/dx = rz, minus h * rx (linear)
    W[1, 1], W[1, 5], W[1, 7], W[1, 11] = n1, n2, n3, n4
    W[1, 3], W[1, 9] = -head_m * la, -head_m * lb
    # x: u linear, plus h * ry with ry = -dw/dx from the Hermite derivative
    W[0, 0], W[0, 6] = la, lb
    W[0, 2], W[0, 4], W[0, 8], W[0, 10] = -head_m * d1, head_m * d2, -head_m * d3, head_m * d4
    return W


def basis_path(params: TrackParameters, fmax_hz: float, share_min: float, keep_below_hz: float = 0.0) -> Path:
    """Where the modal basis of a track configuration is cached (it depends on the track
    parameters only, so a command can tell before assembling anything)."""
    key = json.dumps([config_hash(params), MODEL_VERSION, _BASIS_VERSION, fmax_hz, share_min, keep_below_hz])
    return cache_dir() / f"basis-{hashlib.sha256(key.encode()).hexdigest()[:16]}.npz"


def modal_track(model: TrackModel, fmax_hz: float, rail_share_min: float, use_cache: bool = True,
                keep_below_hz: float = 0.0) -> ModalTrack:
    """The reduced track (cached on disk by configuration hash): the modes below
    ``fmax_hz`` with at least ``rail_share_min`` of their kinetic energy in the rail, and
    every mode below ``keep_below_hz``."""
    path = basis_path(model.params, fmax_hz, rail_share_min, keep_below_hz)
    mesh = model.mesh
    head = float(model.rail_point_offset("head")[2])
    elems = np.asarray(mesh.head_elements, dtype=np.int64)
    arc = np.asarray(mesh.rail_arc_m, float)
    C = mesh.circumference_m
    start = arc[elems[:, 0]]
    end = arc[elems[:, 1]]
    length = np.mod(end - start, C)
    length[length == 0] = C  # cannot happen on a ring of >1 element
    order = np.argsort(start)
    elems, start, length = elems[order], start[order], length[order]
    if use_cache and path.exists():
        try:
            with np.load(path) as z:
                return ModalTrack(z["omega"], z["zeta"], z["rail_shapes"], arc, elems, start, length, head, C,
                                  int(z["n_total"]), z["res_dofs"], z["res_shapes"], z["damping"], z["residual"])
        except (OSError, KeyError, ValueError):
            pass
    lam, phi = craig_bampton_modes(model, fmax_hz, low_memory=True)
    omega = np.sqrt(np.maximum(lam, 0.0))
    n_total = omega.size
    n_rail = mesh.n_rail_nodes
    ok = omega > 1.0
    residual = residual_flexibility(model, phi[: DOF_PER_NODE * n_rail, ok], omega[ok],
                                    head_node_order(arc, n_rail))
    # kinetic share of the rail and diagonal modal damping
    m_rail = np.einsum("ij,ij->j", phi, model.M["rail"] @ phi)
    m_all = np.einsum("ij,ij->j", phi, model.mass() @ phi)
    keep = ((m_rail / m_all >= rail_share_min) | (omega < 2 * np.pi * keep_below_hz)) & (omega > 1.0)
    phi = phi[:, keep]
    omega = omega[keep]
    damping = phi.T @ (model.damping() @ phi)
    k_steel = np.einsum("ij,ij->j", phi, model.steel_stiffness() @ phi)
    eta = model.params.material.loss_factor
    damping[np.diag_indices_from(damping)] += eta * k_steel / omega
    damping = 0.5 * (damping + damping.T)
    zeta = np.diag(damping) / (2.0 * omega)
    # the head's nodes (the first n_rail; with a flexible web the foot beam's follow)
    rail_shapes = np.ascontiguousarray(phi[: DOF_PER_NODE * n_rail].reshape(n_rail, DOF_PER_NODE, -1))
    res_dofs = resilient_dofs(model)
    res_shapes = np.ascontiguousarray(phi[res_dofs])
    if use_cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.stem + ".tmp.npz")
            np.savez(tmp, omega=omega, zeta=zeta, rail_shapes=rail_shapes, n_total=n_total, res_dofs=res_dofs,
                     res_shapes=res_shapes, damping=damping, residual=residual)
            tmp.replace(path)
        except OSError:
            pass
    return ModalTrack(omega, zeta, rail_shapes, arc, elems, start, length, head, C, n_total, res_dofs, res_shapes,
                      damping, residual)


def head_node_order(rail_arc_m: NDArray[np.float64], n_head: int) -> NDArray[np.int64]:
    """The head nodes (the first ``n_head`` rail nodes) in arc order along the ring; the
    two nodes of a joint sit at one arc, side by side."""
    return np.argsort(np.asarray(rail_arc_m)[:n_head], kind="stable").astype(np.int64)


def residual_flexibility(model: TrackModel, rail_rows: NDArray[np.float64], omega: NDArray[np.float64],
                         order: NDArray[np.int64]) -> NDArray[np.float64]:
    """Static flexibility of the modes a basis leaves out above its top frequency, between
    head nodes near each other: ``K^-1 - sum phi phi^T / omega^2`` over every mode below it
    (``rail_rows``: their head-node rows, (6 n_rail, n)), as blocks
    (n_rail, 2 RESIDUAL_BAND + 1, 6, 6) along ``order`` (the head nodes in arc order).

    Above a few kHz the left-out modes are what makes the rail head stiffer than the kept
    modes alone say (the point receptance 6 dB high at 6.3 kHz without it); they respond
    quasi-statically below modal_fmax, so a static correction is what they add there."""
    lu = spla.splu(model.stiffness().tocsc())
    n = order.size
    band = RESIDUAL_BAND
    out = np.zeros((n, 2 * band + 1, DOF_PER_NODE, DOF_PER_NODE))
    pos = np.empty(int(order.max()) + 1, dtype=np.int64)
    pos[order] = np.arange(n)
    chunk = 64
    for c0 in range(0, n, chunk):
        nodes = order[c0:c0 + chunk]
        rhs = np.zeros((model.ndof, DOF_PER_NODE * nodes.size))
        for i, a in enumerate(nodes):
            rhs[DOF_PER_NODE * a + np.arange(DOF_PER_NODE), DOF_PER_NODE * i + np.arange(DOF_PER_NODE)] = 1.0
        X = lu.solve(rhs)
        for i, a in enumerate(nodes):
            p = pos[a]
            for j in range(-band, band + 1):
                b = order[(p + j) % n]
                out[p, band + j] = X[DOF_PER_NODE * b + np.arange(DOF_PER_NODE)][:, DOF_PER_NODE * i:DOF_PER_NODE * i + 6].T
    rows = rail_rows.reshape(-1, DOF_PER_NODE, rail_rows.shape[1])[order] / omega  # (n, 6, modes) in arc order
    for j in range(-band, band + 1):
        out[:, band + j] -= np.einsum("aim,ajm->aij", rows, np.roll(rows, -j, axis=0))
    return out


def resilient_dofs(model: TrackModel) -> NDArray[np.int64]:
    """Every DOF a pad or a fastening (clipped or not) connects, ascending."""
    parts = ("pad", "fastening_clipped", "fastening_unclipped")
    return np.unique(np.concatenate([model.K[p].tocoo().row for p in parts] + [model.C[p].tocoo().row for p in parts]))


def modal_receptance(track: ModalTrack, shape_a: NDArray[np.float64], shape_b: NDArray[np.float64],
                     f_hz: NDArray[np.float64]) -> NDArray[np.complex128]:
    """Receptance (m/N) between two modal shape rows (n_modes,) with diagonal damping."""
    w = 2 * np.pi * np.asarray(f_hz, float)[:, None]
    den = track.omega**2 - w**2 + 2j * track.zeta * track.omega * w
    return np.sum(shape_a * shape_b / den, axis=1)


def node_point_shape(track: ModalTrack, node: int, offset_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3, n_modes) displacement of a point rigidly offset from a rail node."""
    return rigid_offset(np.asarray(offset_m, float)) @ track.rail_shapes[node]
