"""Exact dynamic condensation of the sleepers onto the rail, for fast FRF sweeps.

Each sleeper with its pads touches the rail only through its fastening at one rail
node, so the dynamic stiffness of the whole ring reduces, frequency by frequency and
without approximation, to the rail DOFs plus a 6x6 block per rail seat:

    Z_rail(w) = Z_RR(w) - sum_j Z_Rj(w) Z_jj(w)^-1 Z_jR(w)

Sleepers whose local matrices are identical (same sleeper, pads and fastening type)
share one small dense solve per frequency. The reduced system has about half the DOFs
of the full one and solves about three times faster; it gives the same receptance at
the rail to round-off (tested against the full solve).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.linalg import solve_banded
from numpy.typing import NDArray

from solver_bridge.track_model import DOF_PER_NODE, TrackModel, node_dofs


def on_shared_pattern(
    mats: list[sp.spmatrix], extra: sp.spmatrix | None = None
) -> tuple[sp.csc_matrix, list[NDArray[np.float64]]]:
    """Lay several sparse matrices on the union of their sparsity patterns (plus
    ``extra``'s), so any linear combination is a vector operation on data arrays.

    Returns the sorted CSC pattern and one data array per matrix, aligned with it.
    """
    n = mats[0].shape[0]
    pattern = sum((abs(m) for m in mats), sp.csc_matrix((n, n)))
    if extra is not None:
        pattern = pattern + abs(extra)
    pattern = pattern.tocsc()
    pattern.sort_indices()
    keys = np.repeat(np.arange(n), np.diff(pattern.indptr)).astype(np.int64) * n + pattern.indices
    data = []
    for m in mats:
        m = sp.csc_matrix(m)
        m.sum_duplicates()
        m.sort_indices()
        mk = np.repeat(np.arange(n), np.diff(m.indptr)).astype(np.int64) * n + m.indices
        d = np.zeros(keys.size)
        d[np.searchsorted(keys, mk)] = m.data
        data.append(d)
    return pattern, data


class CondensedRail:
    """Rail-only dynamic stiffness of a :class:`TrackModel` at any frequency."""

    def __init__(self, model: TrackModel) -> None:
        mesh = model.mesh
        n_r = DOF_PER_NODE * mesh.n_rail_block_nodes
        self.n_rail_dofs = n_r
        eta = model.params.material.loss_factor
        mats = [model.steel_stiffness(), model.resilient_stiffness(), model.damping(), model.mass()]
        self.eta = eta
        rr = [m[:n_r, :n_r].tocsc() for m in mats]
        seats = np.concatenate([node_dofs(int(nd)) for nd in mesh.rail_seat_node_at_sleeper])
        blocks = sp.coo_matrix(
            (np.ones(DOF_PER_NODE**2 * len(mesh.rail_seat_node_at_sleeper)),
             (np.repeat(seats.reshape(-1, DOF_PER_NODE), DOF_PER_NODE, axis=1).ravel(),
              np.tile(seats.reshape(-1, DOF_PER_NODE), (1, DOF_PER_NODE)).ravel())),
            shape=(n_r, n_r),
        )
        pattern, self.rr_data = on_shared_pattern(rr, blocks)
        self.indices, self.indptr = pattern.indices, pattern.indptr
        keys = np.repeat(np.arange(n_r), np.diff(pattern.indptr)).astype(np.int64) * n_r + pattern.indices

        # one group per distinct sleeper subsystem; positions of each seat's 6x6 block
        dense = [m.tocsr() for m in mats]
        groups: dict[bytes, int] = {}
        self.group_mats: list[tuple[NDArray[np.float64], ...]] = []
        self.seat_group: list[int] = []
        self.seat_positions: list[NDArray[np.int64]] = []
        for j in range(model.params.layout.n_sleepers):
            r = node_dofs(int(mesh.rail_seat_node_at_sleeper[j]))
            s = np.concatenate([node_dofs(int(nd)) for nd in mesh.sleeper_nodes[j]])
            local = tuple(
                np.hstack([m[r][:, s].toarray().ravel(), m[s][:, s].toarray().ravel()]) for m in dense
            )
            # identical up to round-off (node frames differ by the ring angle only)
            key = b"".join(np.round(loc / (1e-9 * (np.max(np.abs(loc)) or 1.0))).astype(np.int64).tobytes() for loc in local)
            if key not in groups:
                groups[key] = len(self.group_mats)
                ns = s.size
                self.group_mats.append(
                    tuple(np.concatenate([loc[: DOF_PER_NODE * ns].reshape(DOF_PER_NODE, ns).ravel(), loc[DOF_PER_NODE * ns:]])
                          for loc in local)
                )
            self.seat_group.append(groups[key])
            cc, rw = np.meshgrid(r, r, indexing="ij")  # column-major key: col * n + row
            k6 = (cc.astype(np.int64) * n_r + rw).ravel()
            pos = np.searchsorted(keys, k6)
            if not np.all(keys[np.minimum(pos, keys.size - 1)] == k6):
                raise RuntimeError("seat block missing from the rail pattern")
            self.seat_positions.append(pos)
        self.n_sleeper_dofs = DOF_PER_NODE * mesh.sleeper_nodes.shape[1]
        self._banded_layout(pattern, mesh.n_rail_nodes, mesh.n_rail_beams)
        self.seat_group_arr = np.asarray(self.seat_group)
        self.seat_positions_arr = np.asarray(self.seat_positions)

    def _banded_layout(self, pattern: sp.csc_matrix, n_nodes: int, n_beams: int = 1) -> None:
        """Fold the ring (station order 0, N-1, 1, N-2, ...; a station's head and foot
        nodes side by side) so its matrix is banded, and precompute where each stored
        entry lands in LAPACK band storage."""
        fold = np.empty(n_nodes, dtype=np.int64)
        fold[0::2] = np.arange((n_nodes + 1) // 2)
        fold[1::2] = n_nodes - 1 - np.arange(n_nodes // 2)
        node_perm = (fold[:, None] + n_nodes * np.arange(n_beams)[None, :]).ravel()  # position p holds node_perm[p]
        perm = (DOF_PER_NODE * node_perm[:, None] + np.arange(DOF_PER_NODE)[None, :]).ravel()
        inv = np.empty_like(perm)
        inv[perm] = np.arange(perm.size)
        self.perm = perm
        cols = np.repeat(np.arange(self.n_rail_dofs), np.diff(pattern.indptr))
        pi, pj = inv[pattern.indices], inv[cols]
        self.kl = int(np.max(pi - pj))
        self.ku = int(np.max(pj - pi))
        self.band_rows = self.ku + pi - pj
        self.band_cols = pj

    def _correction(self, g: int, omega: float) -> NDArray[np.complex128]:
        ns = self.n_sleeper_dofs
        ks, kr, c, m = self.group_mats[g]
        z = kr + (1.0 + 1j * self.eta) * ks + 1j * omega * c - omega * omega * m
        z_rs = z[: DOF_PER_NODE * ns].reshape(DOF_PER_NODE, ns)
        z_ss = z[DOF_PER_NODE * ns:].reshape(ns, ns)
        # symmetric system: Z_sR = Z_Rs^T
        return z_rs @ np.linalg.solve(z_ss, z_rs.T)

    def _data(self, omega: float) -> NDArray[np.complex128]:
        ks, kr, c, m = self.rr_data
        data = kr + (1.0 + 1j * self.eta) * ks + (1j * omega) * c - (omega * omega) * m
        corr = [self._correction(g, omega) for g in range(len(self.group_mats))]
        for j, g in enumerate(self.seat_group):
            # seat_positions are laid out column-major (col, row): transpose the block
            data[self.seat_positions[j]] -= corr[g].T.ravel()
        return data

    def dynamic_stiffness(self, omega: float) -> sp.csc_matrix:
        """Condensed rail dynamic stiffness (N/m, N/rad) at ``omega`` rad/s."""
        data = self._data(omega)
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(self.n_rail_dofs, self.n_rail_dofs))

    def receptances(
        self, loads: NDArray[np.float64], responses: NDArray[np.float64], freqs_hz: NDArray[np.float64]
    ) -> NDArray[np.complex128]:
        """(n_freq, k): ``responses[i] . x_i`` for each unit load vector ``loads[i]``
        (both (k, n_dofs), rail DOFs only), one banded factorisation per frequency for
        all k loads."""
        n_r = self.n_rail_dofs
        loads = np.atleast_2d(loads)
        responses = np.atleast_2d(responses)
        if np.any(loads[:, n_r:]) or np.any(responses[:, n_r:]):
            raise ValueError("condensed solve needs loads and responses on rail DOFs")
        fp = loads[:, :n_r][:, self.perm].T.astype(np.complex128)
        bp = responses[:, :n_r][:, self.perm].T
        ab = np.zeros((self.kl + self.ku + 1, n_r), dtype=np.complex128)
        out = np.empty((len(freqs_hz), loads.shape[0]), dtype=np.complex128)
        for i, fr in enumerate(freqs_hz):
            ab[:] = 0.0
            ab[self.band_rows, self.band_cols] = self._data(2.0 * np.pi * float(fr))
            x = solve_banded((self.kl, self.ku), ab, fp, overwrite_ab=True, check_finite=False)
            out[i] = np.sum(bp * x, axis=0)
        return out

    def receptance(
        self, load: NDArray[np.float64], response: NDArray[np.float64], freqs_hz: NDArray[np.float64]
    ) -> NDArray[np.complex128]:
        """response . x for a unit load vector; both vectors over the full model's DOFs
        but nonzero on rail DOFs only."""
        n_r = self.n_rail_dofs
        if np.any(load[n_r:]) or np.any(response[n_r:]):
            raise ValueError("condensed solve needs load and response on rail DOFs")
        f = load[:n_r].astype(np.complex128)
        b = response[:n_r]
        fp, bp = f[self.perm], b[self.perm]
        ab = np.zeros((self.kl + self.ku + 1, n_r), dtype=np.complex128)
        out = np.empty(len(freqs_hz), dtype=np.complex128)
        for i, fr in enumerate(freqs_hz):
            ab[:] = 0.0
            ab[self.band_rows, self.band_cols] = self._data(2.0 * np.pi * float(fr))
            x = solve_banded((self.kl, self.ku), ab, fp, overwrite_ab=True, check_finite=False)
            out[i] = bp @ x
        return out
