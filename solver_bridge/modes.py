"""Undamped eigenmodes of the ring track, with where their energy lies.

Up to 10 kHz the ring has thousands of modes (every rail wave family makes a comb of
ring modes, and each of the 100 sleepers has its own). Two solvers:

* :func:`craig_bampton_modes` (default): each sleeper, with its pads and fastening, is
  reduced to its six interface constraint modes at the rail node plus its
  fixed-interface modes below ``2 * fmax`` (Craig-Bampton); then the ring is cut at four
  stations into arcs, each reduced the same way onto the cut (its modes below
  ``3 * fmax``). The small coupled problem is solved densely (LAPACK divide and
  conquer). Below fmax the frequencies are within 0.05 % (tested against the full model).
* :func:`eigen_slices`: the full model by shift-invert Lanczos (ARPACK) over
  consecutive spectrum slices: each slice holds every eigenvalue within its reach.
  Exact but slow for thousands of modes; the reference the reduction is tested on.

The hysteretic loss factor and the dampers are left out: these are the modes of the
conservative system that the damped FRF peaks sit near.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from solver_bridge.frf import classify_mode, dominant_wavelengths
from solver_bridge.schema import to_mapping
from solver_bridge.track_model import ALL_PARTS, STEEL_PARTS, TrackModel
from solver_bridge.track_parameters import TrackParameters

MODEL_VERSION = "ring-timoshenko-web-3"  # 3: two-level reduction (arcs of the ring)
_SLICE_K = 320


def config_hash(params: TrackParameters) -> str:
    """Stable hash of everything the model is built from (plus the model version)."""
    doc = json.dumps({"v": MODEL_VERSION, "p": to_mapping(params)}, sort_keys=True, default=float)
    return hashlib.sha256(doc.encode()).hexdigest()[:16]


def cache_dir() -> Path:
    """Where assembled results are cached: $VTRACK_CACHE or ~/.cache/vtrack."""
    root = os.environ.get("VTRACK_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "vtrack")
    return Path(root)


def eigen_slices(model: TrackModel, fmax_hz: float, k: int = _SLICE_K) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """All eigenpairs with frequency below ``fmax_hz``: (omega^2 ascending, shapes).

    Shapes are M-normalised columns.
    """
    K = model.stiffness().tocsc()
    M = model.mass().tocsc()
    lam_max = (2.0 * np.pi * fmax_hz) ** 2
    k = min(k, model.ndof - 2)
    vals: list[NDArray[np.float64]] = []
    vecs: list[NDArray[np.float64]] = []
    covered = 0.0  # every eigenvalue below this is collected
    sigma = 0.0
    while covered < lam_max:
        lam, phi = spla.eigsh(K, k=k, M=M, sigma=sigma, which="LM")
        order = np.argsort(lam)
        lam, phi = lam[order], phi[:, order]
        reach = float(np.max(np.abs(lam - sigma)))
        low, high = sigma - reach, sigma + reach
        if low > covered * (1 + 1e-9) and covered > 0:
            # the slice missed part of the spectrum: move the shift back and retry
            sigma = 0.5 * (covered + sigma)
            continue
        top = high - 1e-7 * reach  # boundary eigenvalues may be split: take them next time
        keep = (lam > covered) & (lam < top)
        vals.append(lam[keep])
        vecs.append(phi[:, keep])
        covered = top
        sigma = covered + 0.45 * (lam[-1] - lam[0])
    lam = np.concatenate(vals)
    phi = np.hstack(vecs)
    sel = lam <= lam_max
    order = np.argsort(lam[sel])
    return lam[sel][order], phi[:, sel][:, order]


SECTIONS = 4  # the ring cut into this many arcs for the second reduction level
# the arcs keep their fixed-interface modes below this multiple of fmax: at 2 the modes
# near fmax came out up to 0.13 % high on the default ring, at 3 within 0.035 %
SECTION_CUTOFF_FACTOR = 3.0
# and never below this (Hz): a low fmax leaves an arc too few modes for the ring's long
# waves (0.33 % off at 1.5 kHz on a 40-sleeper ring with 3 * fmax alone)
SECTION_CUTOFF_MIN_HZ = 20000.0


def _sections_modes(
    kr: "sp.csr_matrix", mr: "sp.csr_matrix", cut: NDArray[np.int64], lam_cut: float, lam_max: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """The second Craig-Bampton level: the sleeper-reduced ring (sparse ``kr``, ``mr``)
    cut at the DOFs ``cut`` into arcs, each arc reduced to the cut's constraint modes plus
    its fixed-interface modes below ``lam_cut``; the small coupled problem is solved densely.

    Why: the one-level problem is dense in about 7,000 unknowns on the default ring (an
    eigen-solve of minutes on two cores); the arcs are a quarter of that each, and their
    modes with the cut's 24 DOF give a problem of about 4,000. Returns (omega^2, shapes in
    the one-level coordinates), or None when the cut does not split the ring.
    """
    import scipy.linalg as sla
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    n = kr.shape[0]
    b = np.unique(cut)
    inner = np.setdiff1d(np.arange(n), b)
    n_comp, label = connected_components((abs(kr) + abs(mr))[inner][:, inner], directed=False)
    if n_comp < 2:
        return None
    kbb = kr[b][:, b].toarray()
    mbb = mr[b][:, b].toarray()
    arcs = []
    for c in range(n_comp):
        ic = inner[label == c]
        kii = kr[ic][:, ic].toarray()
        mii = mr[ic][:, ic].toarray()
        kib = kr[ic][:, b].toarray()
        mib = mr[ic][:, b].toarray()
        psi = -np.linalg.solve(kii, kib)  # constraint modes: the arc follows its cut statically
        lam_c, phi_c = sla.eigh(kii, mii, driver="gvd", overwrite_a=True, overwrite_b=True, check_finite=False)
        phi_c = phi_c[:, lam_c < lam_cut]
        kbb += kib.T @ psi
        mpsi = mii @ psi + mib
        mbb += psi.T @ mpsi + mib.T @ psi
        arcs.append((ic, psi, phi_c, lam_c[lam_c < lam_cut], phi_c.T @ mpsi))
    nb = b.size
    n2 = nb + sum(a[3].size for a in arcs)
    k2 = np.zeros((n2, n2))
    m2 = np.zeros((n2, n2))
    k2[:nb, :nb] = 0.5 * (kbb + kbb.T)
    m2[:nb, :nb] = 0.5 * (mbb + mbb.T)
    o = nb
    for _ic, _psi, _phi, lam_c, mqb in arcs:
        nq = lam_c.size
        # fixed-interface modes are M-normalised and uncoupled in stiffness from the cut
        k2[o:o + nq, o:o + nq] = np.diag(lam_c)
        m2[o:o + nq, o:o + nq] = np.eye(nq)
        m2[o:o + nq, :nb] = mqb
        m2[:nb, o:o + nq] = mqb.T
        o += nq
    # divide and conquer on the whole (small) spectrum, low_memory or not: a value window
    # (MRRR) took 2.5x as long here, and this problem is a third of the one-level one's size
    lam, y = sla.eigh(k2, m2, driver="gvd", overwrite_a=True, overwrite_b=True, check_finite=False)
    keep = lam <= lam_max
    lam, y = lam[keep], y[:, keep]
    q = np.empty((n, lam.size))
    q[b] = y[:nb]
    o = nb
    for ic, psi, phi_c, lam_c, _ in arcs:
        q[ic] = psi @ y[:nb] + phi_c @ y[o:o + lam_c.size]
        o += lam_c.size
    return lam, q


def craig_bampton_modes(
    model: TrackModel, fmax_hz: float, cutoff_factor: float = 2.0, low_memory: bool = False, sections: int = SECTIONS
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """All eigenpairs below ``fmax_hz`` via Craig-Bampton reduction of the sleepers.

    Returns (omega^2 ascending, M-normalised shapes over the full model's DOFs).
    The ring is then cut at ``sections`` stations into arcs for a second level
    (:func:`_sections_modes`); with ``sections`` < 2, or a ring the cut does not split,
    it is solved in one level, where ``low_memory`` computes
    only the wanted eigenvectors (MRRR on a value window) instead of the whole spectrum by
    divide and conquer: slower, but about half the memory.
    """
    import scipy.linalg as sla
    import scipy.sparse as sp

    from solver_bridge.track_model import DOF_PER_NODE, node_dofs

    mesh = model.mesh
    K = model.stiffness().tocsr()
    M = model.mass().tocsr()
    n_r = DOF_PER_NODE * mesh.n_rail_block_nodes
    lam_cut = (2 * np.pi * cutoff_factor * fmax_hz) ** 2
    rows: list[NDArray[np.int64]] = [np.arange(n_r)]
    cols: list[NDArray[np.int64]] = [np.arange(n_r)]
    vals: list[NDArray[np.float64]] = [np.ones(n_r)]
    n_col = n_r
    cache: dict[bytes, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
    for j in range(model.params.layout.n_sleepers):
        r = node_dofs(int(mesh.rail_seat_node_at_sleeper[j]))
        s = np.concatenate([node_dofs(int(nd)) for nd in mesh.sleeper_nodes[j]])
        kss = K[s][:, s].toarray()
        ksr = K[s][:, r].toarray()
        mss = M[s][:, s].toarray()
        key = np.round(np.concatenate([kss.ravel(), ksr.ravel(), mss.ravel()]) / 1e-9 / np.max(np.abs(kss))).astype(np.int64).tobytes()
        if key not in cache:
            psi = -np.linalg.solve(kss, ksr)
            lam_s, phi_s = sla.eigh(kss, mss)
            cache[key] = (psi, phi_s[:, lam_s < lam_cut])
        psi, phi_s = cache[key]
        nq = phi_s.shape[1]
        # constraint modes: sleeper DOFs follow the rail node statically
        rr, cc = np.meshgrid(s, r, indexing="ij")
        rows.append(rr.ravel()); cols.append(cc.ravel()); vals.append(psi.ravel())
        qcols = n_col + np.arange(nq)
        rr, cc = np.meshgrid(s, qcols, indexing="ij")
        rows.append(rr.ravel()); cols.append(cc.ravel()); vals.append(phi_s.ravel())
        n_col += nq
    T = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(model.ndof, n_col))
    lam_max = (2 * np.pi * fmax_hz) ** 2
    kr_s = (T.T @ K @ T).tocsr()
    mr_s = (T.T @ M @ T).tocsr()
    n_st = mesh.n_rail_nodes
    cut = np.concatenate([DOF_PER_NODE * (int(round(k * n_st / sections)) + n_st * b) + np.arange(DOF_PER_NODE)
                          for k in range(sections) for b in range(mesh.n_rail_beams)])
    lam_arcs = (2 * np.pi * max(SECTION_CUTOFF_FACTOR * fmax_hz, SECTION_CUTOFF_MIN_HZ)) ** 2
    two = None if sections < 2 else _sections_modes(kr_s, mr_s, cut, lam_arcs, lam_max)
    if two is not None:
        lam, q = two
        return lam, np.asarray(T @ q)
    if low_memory:
        # Fortran order throughout, so LAPACK/BLAS work in place (no n^2 copies)
        from scipy.linalg.blas import dtrsm

        mr = mr_s.toarray(order="F")
        L = sla.cholesky(mr, lower=True, overwrite_a=True, check_finite=False)
        del mr
        a = kr_s.toarray(order="F")
        a = dtrsm(1.0, L, a, side=0, lower=1, trans_a=0, overwrite_b=1)  # L^-1 K
        a = dtrsm(1.0, L, a, side=1, lower=1, trans_a=1, overwrite_b=1)  # (L^-1 K) L^-T
    else:
        kr = kr_s.toarray()
        mr = mr_s.toarray()
        kr = 0.5 * (kr + kr.T)
        mr = 0.5 * (mr + mr.T)
        # standard form with the Cholesky factor of M
        L = sla.cholesky(mr, lower=True, overwrite_a=True, check_finite=False)
        a = sla.solve_triangular(L, kr, lower=True, overwrite_b=True, check_finite=False)
        a = sla.solve_triangular(L, a.T, lower=True, overwrite_b=True, check_finite=False)
    if low_memory:
        # symmetric up to round-off; eigh reads the lower triangle only
        lam, y = sla.eigh(a, driver="evr", subset_by_value=(-np.inf, lam_max), overwrite_a=True, check_finite=False)
    else:
        a = 0.5 * (a + a.T)
        # divide and conquer on the whole spectrum is faster here than MRRR on a window:
        # the reduced problem is only a few times larger than the number of modes wanted
        lam, y = sla.eigh(a, driver="evd", overwrite_a=True, check_finite=False)
        keep = lam <= lam_max
        lam, y = lam[keep], y[:, keep]
    q = sla.solve_triangular(L, y, lower=True, trans="T", overwrite_b=True, check_finite=False)
    return lam, np.asarray(T @ q)


@dataclass(frozen=True)
class ModeTable:
    """Per mode: frequency, dominant direction, energy shares, wavelength, description."""

    frequencies_hz: NDArray[np.float64]
    direction: list[str]
    strain_shares: dict[str, NDArray[np.float64]]
    kinetic_shares: dict[str, NDArray[np.float64]]
    wavelength_m: list[float | None]
    mode: list[str]

    def as_rows(self) -> list[dict[str, object]]:
        rows = []
        for i, f in enumerate(self.frequencies_hz):
            rows.append({
                "f_hz": float(f),
                "direction": self.direction[i],
                "wavelength_m": self.wavelength_m[i],
                "mode": self.mode[i],
                "strain_energy_shares": {p: float(v[i]) for p, v in self.strain_shares.items()},
                "kinetic_energy_shares": {p: float(v[i]) for p, v in self.kinetic_shares.items()},
            })
        return rows

    def to_json(self) -> str:
        return json.dumps(self.as_rows())

    @staticmethod
    def from_json(text: str) -> "ModeTable":
        rows = json.loads(text)
        parts = list(rows[0]["strain_energy_shares"]) if rows else list(ALL_PARTS)
        kparts = list(rows[0]["kinetic_energy_shares"]) if rows else list(STEEL_PARTS)
        return ModeTable(
            frequencies_hz=np.array([r["f_hz"] for r in rows]),
            direction=[r["direction"] for r in rows],
            strain_shares={p: np.array([r["strain_energy_shares"][p] for r in rows]) for p in parts},
            kinetic_shares={p: np.array([r["kinetic_energy_shares"][p] for r in rows]) for p in kparts},
            wavelength_m=[r["wavelength_m"] for r in rows],
            mode=[r["mode"] for r in rows],
        )


def mode_table(model: TrackModel, lam: NDArray[np.float64], phi: NDArray[np.float64]) -> ModeTable:
    """Energy bookkeeping of eigenmodes (strain per component, kinetic per part)."""
    strain = {p: np.einsum("ij,ij->j", phi, model.K[p] @ phi) for p in ALL_PARTS}
    total = sum(strain.values())
    strain = {p: v / total for p, v in strain.items()}
    kin = {p: np.einsum("ij,ij->j", phi, model.M[p] @ phi) for p in STEEL_PARTS}
    ktot = sum(kin.values())
    M = model.mass()
    comp_kin = {}
    for c, name in ((0, "x"), (1, "y"), (2, "z")):
        mask = np.zeros(model.ndof)
        mask[c::6] = 1.0
        pm = phi * mask[:, None]
        comp_kin[name] = np.einsum("ij,ij->j", pm, M @ pm)
    rail_comp = {}
    for c, name in ((0, "rail_x"), (1, "rail_y"), (2, "rail_z"), (3, "rail_torsion")):
        mask = np.zeros(model.ndof)
        mask[model.rail_dofs(c)] = 1.0
        pm = phi * mask[:, None]
        rail_comp[name] = np.einsum("ij,ij->j", pm, model.M["rail"] @ pm)
    kin_shares = {p: v / ktot for p, v in kin.items()}
    kin_shares.update({k: v / ktot for k, v in rail_comp.items()})
    names = np.array(["x", "y", "z"])
    direction = list(names[np.argmax(np.vstack([comp_kin[n] for n in names]), axis=0)])
    span = model.mesh.circumference_m / model.params.layout.n_sleepers
    wl: list[float | None] = [None] * lam.size
    for comp, name in ((0, "x"), (1, "y"), (2, "z")):
        idx = [i for i in range(lam.size) if direction[i] == name]
        if idx:
            u = phi[np.ix_(model.rail_dofs(comp), idx)].astype(complex)
            for i, lw in zip(idx, dominant_wavelengths(model.mesh.rail_arc_m, u, model.mesh.circumference_m)):
                wl[i] = lw
    labels = []
    for i in range(lam.size):
        lw = wl[i]
        labels.append(
            classify_mode(
                direction[i],
                {p: float(strain[p][i]) for p in ALL_PARTS},
                {k: float(v[i]) for k, v in kin_shares.items()},
                lw,
                span,
            )
        )
    return ModeTable(np.sqrt(np.maximum(lam, 0.0)) / (2 * np.pi), direction, strain, kin_shares, wl, labels)


def track_modes(model: TrackModel, fmax_hz: float, use_cache: bool = True) -> ModeTable:
    """Mode table up to ``fmax_hz``, cached on disk by configuration hash."""
    path = cache_dir() / f"modes-{config_hash(model.params)}-{fmax_hz:.0f}.json"
    if use_cache and path.exists():
        try:
            return ModeTable.from_json(path.read_text())
        except (ValueError, KeyError):
            pass  # a damaged cache entry is recomputed
    lam, phi = craig_bampton_modes(model, fmax_hz)
    table = mode_table(model, lam, phi)
    if use_cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp")
            tmp.write_text(table.to_json())
            tmp.replace(path)
        except OSError:
            pass  # caching is an optimisation only
    return table
