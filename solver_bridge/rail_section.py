"""Cross-section properties of the S7 light rail, derived numerically from its outline.

The V-Track rails are S7 light rails (DIN 5901 "Feldbahnschiene S7", nominally 6.75 to
6.9 kg/m). The 3D Timoshenko beam model of the rail needs the area, the two bending
second moments, the Saint-Venant torsion constant, the height of the shear centre and
the two Timoshenko shear coefficients. Catalogues give only the first few of these, so
this module derives all of them from one polygon outline of the profile, which makes
the set mutually consistent and its derivation reproducible.

Axes and units
--------------
SI units throughout (m, m^2, m^4, kg/m). Section coordinates are ``(y, z)``: ``y``
lateral with ``y = 0`` on the vertical symmetry axis, ``z`` vertical (up) with
``z = 0`` at the bottom of the foot. These are the lateral and vertical axes of
:mod:`solver_bridge.track_parameters`.

The S7 outline (:func:`s7_outline`)
-----------------------------------
The outline uses the nominal catalogue figures of DIN 5901 S7: height 65 mm, foot
width 50 mm, head width 25 mm, web thickness 5.9 mm. The rolled profile's radii,
the crown radius and the exact flange slopes are *not* modelled: the profile is
approximated by a polygon of straight segments, fillets as chamfers.
The remaining dimensions are assumptions, chosen so that the polygon has the
catalogue mass (about 6.75-6.9 kg/m, i.e. 8.6-8.8 cm^2) and second moments close to
an independent estimate (about 50 cm^4 vertical, 6.6 cm^4 lateral). Half profile
(``y >= 0``, mirrored about ``y = 0``), in mm:

===========================  =====================================================
foot                         flat bottom 50 wide; edge face 4.2 high at y = 25;
                             straight upper flange surface rising to z = 6.0 at
                             y = 6.5 (a taper of about 1:10, edge 4.2 mm thickening
                             towards the web); web fillet as a chamfer from
                             (6.5, 6.0) to (2.95, 8.0)
web                          5.9 thick (y = +-2.95) from z = 8.0 to z = 47.5
head                         fillet chamfer (2.95, 47.5) -> (4.95, 49.5); sloping
                             underside (4.95, 49.5) -> (11.8, 54.0); side faces
                             tapered from 23.6 wide at z = 54.0 to the nominal
                             25 wide at z = 63.0; corner chamfer (12.5, 63.0) ->
                             (10.5, 65.0); flat top at z = 65 (crown radius neglected)
===========================  =====================================================

This gives A = 8.75 cm^2 (6.87 kg/m at 7850 kg/m^3), I_vertical = 51.3 cm^4 and
I_lateral = 6.59 cm^4. The figures are nominal catalogue values approximated by a
polygon, not a measurement of the rig's (worn) rails.

Derivation of the properties (:func:`section_properties`)
---------------------------------------------------------
*Area, centroid, second moments* are exact for the polygon (Green's theorem, the
"shoelace" formulas). ``i_vertical_m4 = integral (z - z_c)^2 dA`` (about the lateral
axis through the centroid: vertical bending), ``i_lateral_m4 = integral (y - y_c)^2 dA``
(about the vertical axis: lateral bending), ``polar_moment_m4`` their sum. The axes
must be principal (``integral (y - y_c)(z - z_c) dA = 0``), as for any section
symmetric about ``y = 0``; other outlines are rejected.

The remaining properties solve boundary-value problems on the cross-section,
discretised by finite volumes on a regular grid of square cells of side
``grid_m``: a cell belongs to the section when its centre lies inside the polygon
(:meth:`matplotlib.path.Path.contains_points`), so the section is represented by a
"staircase" of cells whose boundary faces carry the boundary conditions. The
cell-based (raster) area and moments are used inside these problems so that the
discrete Neumann problems are exactly solvable; the sparse systems are solved by
direct LU (:func:`scipy.sparse.linalg.spsolve`, :func:`scipy.sparse.linalg.factorized`).

*Torsion constant J (Saint-Venant).* Prandtl stress function ``phi``:
``laplacian(phi) = -2`` in the section, ``phi = 0`` on the boundary,
``J = 2 integral phi dA``. Five-point differences on the cell centres; the boundary
condition sits on the cell faces (ghost value ``-phi`` in the outside neighbour), so
a grid-aligned rectangle is represented exactly and converges at second order.

*Shear centre (Trefftz).* Saint-Venant torsion warping function ``omega`` about the
centroid: ``laplacian(omega) = 0``, ``d omega/dn = z n_y - y n_z`` on the boundary
(``y, z`` from the centroid; the shear stress of unit twist rate and shear modulus is
``tau_t = grad(omega) + (-z, y)``). The shear centre is the point about which the
warping function has no product with ``y`` and ``z``:
``z_s - z_c = integral y omega dA / I_lateral`` and
``y_s - y_c = -integral z omega dA / I_vertical``. This is Trefftz's definition: the
flexural shear-stress field of a shear force through this point is orthogonal, in
strain energy, to the torsion field (by the reciprocal theorem), i.e. the force causes
no twist in the energy sense, for any Poisson ratio. For a section symmetric about
``y = 0`` it lies on the symmetry axis; only its height is reported.

*Warping constant (Vlasov).* The same warping function taken about the shear centre,
``omega_s = omega - (z_s - z_c) y``, gives ``I_w = integral omega_s^2 dA``. For S7:
I_w = 3.25e-11 m^6 (a thin-walled estimate from the head's and foot's lateral second
moments gives about 3.7e-11). The beam model does not use it directly: with a flexible
web (:func:`s7_split`) the rail's warping comes from its head and foot beams, whose
two-flange I_w matches this one within 1 %.

*Shear coefficients (energy definition).* Saint-Venant flexure (bending by a
constant shear force ``V``, Poisson ratio ``nu``): the shear stresses satisfy
equilibrium ``div tau = -V z / I_vertical`` (force in ``z``), compatibility
(Beltrami-Michell) ``curl tau = nu/(1+nu) V y / I_vertical`` and ``tau . n = 0`` on
the boundary (and the same with ``y`` and ``z`` interchanged, ``curl tau =
-nu/(1+nu) V z / I_lateral``, for a force in ``y``). Writing
``tau = grad(psi) + a`` with a particular field ``a`` of the required curl leaves a
Neumann problem for the flexure function ``psi``. The torsion field is projected out
(energy orthogonality, i.e. the force acts at the Trefftz shear centre) and the
coefficient follows from the shear strain energy,
``kappa = A_shear / A = V^2 / (A integral tau^2 dA)``; the strain energy of the beam
per unit length is then ``V^2 / (2 kappa G A)``. For a rectangle this gives 5/6 at
``nu = 0``; at ``nu = 0.3`` it gives 0.833 for a section three times deeper than
wide, 0.828 for a square and 0.694 for a section three times wider than deep (the
anticlastic, ``nu``-driven stresses grow with the width). Cowper's (1966)
``10(1+nu)/(12+11nu)`` = 0.850, which uses a mean-displacement rather than an energy
definition and is independent of the aspect ratio, is within 3 % of the first
two. The computed flexure stresses reproduce the classical rectangle solution
(Timoshenko & Goodier, *Theory of Elasticity*, bending of a bar of rectangular
cross section: at ``nu = 0.25`` the
stress at the side, on the neutral axis, is 1.126 times the elementary ``3V/(2A)``
for a square) to better than 1 %.

With the default grid of 0.25 mm (about 14 000 cells) the S7 computation takes
about 0.1 s; :func:`s7_properties` caches it. It gives J = 2.48 cm^4, the shear
centre 16.1 mm above the foot bottom (15.7 mm below the centroid at 31.7 mm, close
to the thin-walled estimate: the lateral-second-moment-weighted mean of the foot and
head heights), kappa = 0.42 for vertical and 0.46 for lateral shear. Halving the
grid changes J, the shear centre and the shear coefficients by less than 0.5 %.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from matplotlib.path import Path
from scipy.sparse.csgraph import connected_components

__all__ = [
    "SectionProperties",
    "SplitSection",
    "s7_outline",
    "section_properties",
    "s7_properties",
    "clip_outline",
    "s7_split",
]

_MM = 1e-3

# Half profile of the S7 rail (y >= 0), mm, counter-clockwise from the foot bottom
# edge to the head top; see the module docstring.
_S7_HALF_MM: tuple[tuple[float, float], ...] = (
    (25.0, 0.0),  # foot bottom edge
    (25.0, 4.2),  # foot edge face top
    (6.5, 6.0),  # tapered upper flange surface, end of the flange
    (2.95, 8.0),  # foot-web fillet (chamfer)
    (2.95, 47.5),  # web face
    (4.95, 49.5),  # web-head fillet (chamfer)
    (11.8, 54.0),  # head underside
    (12.5, 63.0),  # tapered head side, 25 mm head width
    (10.5, 65.0),  # head corner (chamfer), flat top
)


@dataclass(frozen=True)
class SectionProperties:
    """Beam properties of a rail cross-section, SI units.

    Heights are measured from the bottom of the foot (the lowest point of the
    outline). ``y`` is lateral, ``z`` vertical.

    Attributes
    ----------
    area_m2 : float
        Cross-section area, m^2.
    height_m : float
        Overall height (foot bottom to head top), m.
    head_width_m : float
        Widest lateral extent of the outline above the centroid, m.
    foot_width_m : float
        Widest lateral extent of the outline below the centroid, m.
    centroid_height_m : float
        Centroid above the foot bottom, m.
    i_vertical_m4 : float
        Second moment about the lateral (horizontal) axis through the centroid,
        governs vertical bending, m^4.
    i_lateral_m4 : float
        Second moment about the vertical axis through the centroid, governs lateral
        bending, m^4.
    torsion_constant_m4 : float
        Saint-Venant torsion constant J, m^4.
    shear_centre_height_m : float
        Shear centre (Trefftz) above the foot bottom, on the symmetry axis, m.
    shear_coeff_vertical : float
        Timoshenko shear coefficient (shear area / area) for a shear force in z.
    shear_coeff_lateral : float
        Timoshenko shear coefficient (shear area / area) for a shear force in y.
    polar_moment_m4 : float
        ``i_vertical_m4 + i_lateral_m4`` (about the centroid), m^4.
    head_top_height_m : float
        Head top above the foot bottom (equal to ``height_m``), m.
    warping_constant_m6 : float
        Vlasov warping constant about the shear centre, ``integral omega_s^2 dA`` with the
        Saint-Venant warping function taken about the shear centre, m^6.
    """

    area_m2: float
    height_m: float
    head_width_m: float
    foot_width_m: float
    centroid_height_m: float
    i_vertical_m4: float
    i_lateral_m4: float
    torsion_constant_m4: float
    shear_centre_height_m: float
    shear_coeff_vertical: float
    shear_coeff_lateral: float
    polar_moment_m4: float
    head_top_height_m: float
    warping_constant_m6: float = 0.0

    def mass_per_length_kg_m(self, density_kg_m3: float = 7850.0) -> float:
        """Mass per unit length, kg/m.

        Parameters
        ----------
        density_kg_m3 : float, optional
            Material density, kg/m^3 (default: steel, 7850).

        Returns
        -------
        float
            ``density_kg_m3 * area_m2``, kg/m.
        """
        return density_kg_m3 * self.area_m2

    @property
    def shear_centre_offset_m(self) -> float:
        """Shear centre height above the centroid (negative: below it), m."""
        return self.shear_centre_height_m - self.centroid_height_m


def s7_outline() -> np.ndarray:
    """Polygon outline of the S7 light rail profile.

    Nominal DIN 5901 S7 catalogue dimensions (65 mm high, 50 mm foot, 25 mm head,
    5.9 mm web) approximated by straight segments; the assumed intermediate
    dimensions are listed in the module docstring.

    Returns
    -------
    numpy.ndarray
        Shape (N, 2), vertices ``(y, z)`` in m, counter-clockwise, first point not
        repeated; ``y = 0`` on the symmetry axis, ``z = 0`` at the foot bottom.
    """
    right = np.array(_S7_HALF_MM, dtype=float)
    left = right[::-1].copy()
    left[:, 0] *= -1.0
    # The symmetry-axis points (0, 0) and (0, 65) are collinear with their
    # neighbours and so are omitted: the polygon starts at the right foot corner.
    return np.vstack([right, left]) * _MM


# --------------------------------------------------------------------------------------
# Exact polygon moments
# --------------------------------------------------------------------------------------


def _polygon_moments(outline: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """Area, centroid and centroidal second moments of a simple polygon.

    Returns ``(area, y_c, z_c, Iyy, Izz, Iyz)`` with ``Iyy = integral (y-y_c)^2 dA``
    (lateral bending), ``Izz = integral (z-z_c)^2 dA`` (vertical bending),
    ``Iyz = integral (y-y_c)(z-z_c) dA``; area positive for either orientation.
    """
    y, z = outline[:, 0], outline[:, 1]
    # Shift to the first vertex to limit round-off.
    y = y - y[0]
    z = z - z[0]
    y1, z1 = np.roll(y, -1), np.roll(z, -1)
    c = y * z1 - y1 * z
    a = c.sum() / 2.0
    sy = ((y + y1) * c).sum() / 6.0  # integral y dA
    sz = ((z + z1) * c).sum() / 6.0
    iyy = ((y * y + y * y1 + y1 * y1) * c).sum() / 12.0  # integral y^2 dA
    izz = ((z * z + z * z1 + z1 * z1) * c).sum() / 12.0
    iyz = ((y * z1 + 2 * y * z + 2 * y1 * z1 + y1 * z) * c).sum() / 24.0
    if a < 0:  # clockwise
        a, sy, sz, iyy, izz, iyz = -a, -sy, -sz, -iyy, -izz, -iyz
    yc, zc = sy / a, sz / a
    return (
        float(a),
        float(yc + outline[0, 0]),
        float(zc + outline[0, 1]),
        float(iyy - a * yc * yc),
        float(izz - a * zc * zc),
        float(iyz - a * yc * zc),
    )


# --------------------------------------------------------------------------------------
# Raster (cell) discretisation
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Raster:
    """Cells of side ``h`` whose centres lie inside the polygon.

    ``y``, ``z``: cell-centre coordinates of the inside cells relative to the raster
    centroid, m. ``yf_p, yf_q``: cell numbers left/right of each interior face normal
    to y (a "y-face"); ``zf_p, zf_q`` below/above each interior z-face. ``nb_out``:
    number of outside neighbours of each cell. ``yc0, zc0``: raster centroid, m.
    """

    h: float
    y: np.ndarray
    z: np.ndarray
    yf_p: np.ndarray
    yf_q: np.ndarray
    zf_p: np.ndarray
    zf_q: np.ndarray
    nb_out: np.ndarray
    yc0: float
    zc0: float

    @property
    def n(self) -> int:
        return self.y.size

    @property
    def area(self) -> float:
        return self.n * self.h * self.h


def _rasterise(outline: np.ndarray, h: float) -> _Raster:
    ymin, zmin = outline.min(axis=0)
    ymax, zmax = outline.max(axis=0)
    # Cell edges start one cell outside the bounding box, on the grid through
    # (ymin, zmin), so that a grid-aligned rectangle is represented exactly.
    ny = int(math.ceil((ymax - ymin) / h - 1e-9)) + 2
    nz = int(math.ceil((zmax - zmin) / h - 1e-9)) + 2
    yc = ymin + (np.arange(ny) - 0.5) * h
    zc = zmin + (np.arange(nz) - 0.5) * h
    yy, zz = np.meshgrid(yc, zc)  # shape (nz, ny)
    path = Path(np.vstack([outline, outline[:1]]), closed=True)
    inside = path.contains_points(np.column_stack([yy.ravel(), zz.ravel()])).reshape(nz, ny)
    n = int(inside.sum())
    if n < 16:
        raise ValueError(f"grid_m = {h:g} m is too coarse for this outline ({n} cells inside)")
    index = np.full(inside.shape, -1, dtype=np.int64)
    index[inside] = np.arange(n)

    yface = inside[:, :-1] & inside[:, 1:]
    zface = inside[:-1, :] & inside[1:, :]
    yf_p, yf_q = index[:, :-1][yface], index[:, 1:][yface]
    zf_p, zf_q = index[:-1, :][zface], index[1:, :][zface]

    n_in = np.zeros(n, dtype=np.int64)
    np.add.at(n_in, yf_p, 1)
    np.add.at(n_in, yf_q, 1)
    np.add.at(n_in, zf_p, 1)
    np.add.at(n_in, zf_q, 1)

    graph = sp.coo_matrix(
        (np.ones(yf_p.size + zf_p.size), (np.concatenate([yf_p, zf_p]), np.concatenate([yf_q, zf_q]))),
        shape=(n, n),
    )
    ncomp, _ = connected_components(graph, directed=False)
    if ncomp != 1:
        raise ValueError(
            f"grid_m = {h:g} m splits the section into {ncomp} disconnected pieces; use a finer grid"
        )

    y_cells, z_cells = yy[inside], zz[inside]
    y0, z0 = float(y_cells.mean()), float(z_cells.mean())
    return _Raster(
        h=h,
        y=y_cells - y0,
        z=z_cells - z0,
        yf_p=yf_p,
        yf_q=yf_q,
        zf_p=zf_p,
        zf_q=zf_q,
        nb_out=4 - n_in,
        yc0=y0,
        zc0=z0,
    )


def _face_laplacian(r: _Raster) -> sp.csc_matrix:
    """Graph Laplacian of the interior faces (negative semi-definite, Neumann)."""
    p = np.concatenate([r.yf_p, r.zf_p])
    q = np.concatenate([r.yf_q, r.zf_q])
    ones = np.ones(p.size)
    rows = np.concatenate([p, q, p, q])
    cols = np.concatenate([q, p, p, q])
    vals = np.concatenate([ones, ones, -ones, -ones])
    return sp.coo_matrix((vals, (rows, cols)), shape=(r.n, r.n)).tocsc()


def _prandtl_torsion_constant(r: _Raster) -> float:
    """J = 2 integral phi dA with laplacian(phi) = -2, phi = 0 on the cell boundary."""
    lap = _face_laplacian(r) - sp.diags(2.0 * r.nb_out.astype(float))  # ghost value -phi
    phi = spla.spsolve(-lap.tocsc(), np.full(r.n, 2.0 * r.h * r.h))
    return float(2.0 * phi.sum() * r.h * r.h)


@dataclass(frozen=True)
class _FaceField:
    """Shear stress field: normal components on the interior y-faces and z-faces.

    Boundary faces carry zero normal stress (traction-free) and are not stored.
    """

    ty: np.ndarray
    tz: np.ndarray

    def dot(self, other: _FaceField, h: float) -> float:
        return float(h * h * (np.dot(self.ty, other.ty) + np.dot(self.tz, other.tz)))

    def minus(self, other: _FaceField, factor: float) -> _FaceField:
        return _FaceField(self.ty - factor * other.ty, self.tz - factor * other.tz)


def _neumann_field(
    r: _Raster,
    solve: Callable[[np.ndarray], np.ndarray],
    source: np.ndarray,
    a_y_on_yfaces: np.ndarray,
    a_z_on_zfaces: np.ndarray,
) -> tuple[np.ndarray, _FaceField]:
    """Solve ``div(grad psi + a) = source``, ``(grad psi + a) . n = 0`` on the boundary.

    Finite volumes: per cell, the net outflow of ``tau = grad psi + a`` through its
    interior faces equals ``source * h^2`` (boundary faces carry no flux). The
    system is singular (psi up to a constant); the first cell is pinned and psi made
    mean-free. Returns ``psi`` at the cells and ``tau`` on the interior faces.
    """
    h = r.h
    b = source * h * h
    fy = h * a_y_on_yfaces  # flux of a through the y-faces, from p to q
    fz = h * a_z_on_zfaces
    b = b - np.bincount(r.yf_p, fy, r.n) + np.bincount(r.yf_q, fy, r.n)
    b = b - np.bincount(r.zf_p, fz, r.n) + np.bincount(r.zf_q, fz, r.n)
    psi = np.zeros(r.n)
    psi[1:] = solve(b[1:])
    psi -= psi.mean()
    ty = (psi[r.yf_q] - psi[r.yf_p]) / h + a_y_on_yfaces
    tz = (psi[r.zf_q] - psi[r.zf_p]) / h + a_z_on_zfaces
    return psi, _FaceField(ty, tz)


@dataclass(frozen=True)
class _ShearFields:
    """Torsion warping function and the three unit shear-stress fields of a raster.

    ``omega``: torsion warping function at the cells (about the raster centroid);
    ``tau_t``: torsion stresses of unit twist rate and shear modulus; ``tau_v``,
    ``tau_l``: flexure stresses of a unit shear force in z and in y (torsion part not
    yet removed); face-centre coordinates relative to the raster centroid
    (``y_yf, z_yf`` of the y-faces, ``y_zf, z_zf`` of the z-faces); raster second
    moments ``i_lateral`` (integral y^2 dA) and ``i_vertical`` (integral z^2 dA).
    """

    omega: np.ndarray
    tau_t: _FaceField
    tau_v: _FaceField
    tau_l: _FaceField
    y_yf: np.ndarray
    z_yf: np.ndarray
    y_zf: np.ndarray
    z_zf: np.ndarray
    i_lateral: float
    i_vertical: float


def _shear_fields(r: _Raster, nu: float) -> _ShearFields:
    """Solve the torsion-warping and the two flexure problems on one factorisation."""
    h = r.h
    # Raster moments (not the polygon ones): they make the Neumann problems solvable.
    iyy_r = float(np.sum(r.y * r.y)) * h * h  # lateral bending
    izz_r = float(np.sum(r.z * r.z)) * h * h  # vertical bending

    lap = _face_laplacian(r)
    factor = spla.factorized((-lap[1:, 1:]).tocsc())

    def solve(rhs: np.ndarray) -> np.ndarray:
        return -factor(rhs)  # x with lap[1:, 1:] x = rhs

    y_yf = 0.5 * (r.y[r.yf_p] + r.y[r.yf_q])
    z_yf = r.z[r.yf_p]
    y_zf = r.y[r.zf_p]
    z_zf = 0.5 * (r.z[r.zf_p] + r.z[r.zf_q])

    # Torsion: tau_t = grad(omega) + (-z, y), div tau_t = 0, tau_t . n = 0.
    omega, tau_t = _neumann_field(r, solve, np.zeros(r.n), -z_yf, y_zf)
    c_nu = nu / (1.0 + nu)
    # Unit force in z: div tau = -z/Izz, curl tau = c_nu y/Izz; a = (0, c_nu y^2/(2 Izz)).
    _, tau_v = _neumann_field(r, solve, -r.z / izz_r, np.zeros_like(y_yf), c_nu * y_zf**2 / (2.0 * izz_r))
    # Unit force in y: div tau = -y/Iyy, curl tau = -c_nu z/Iyy; a = (c_nu z^2/(2 Iyy), 0).
    _, tau_l = _neumann_field(r, solve, -r.y / iyy_r, c_nu * z_yf**2 / (2.0 * iyy_r), np.zeros_like(z_zf))
    return _ShearFields(omega, tau_t, tau_v, tau_l, y_yf, z_yf, y_zf, z_zf, iyy_r, izz_r)


def section_properties(outline: np.ndarray, grid_m: float = 2.5e-4, nu: float = 0.3) -> SectionProperties:
    """Beam properties of a solid cross-section given by its polygon outline.

    Area, centroid and second moments are exact for the polygon; the torsion
    constant, shear centre and shear coefficients are computed on a regular grid
    (see the module docstring for the derivation).

    Parameters
    ----------
    outline : numpy.ndarray
        Shape (N, 2), vertices ``(y, z)`` in m of a simple polygon (either
        orientation, first point not repeated). ``y`` lateral, ``z`` vertical. The
        centroidal axes must be principal (e.g. a section symmetric about a vertical
        line).
    grid_m : float, optional
        Cell size of the grid for the numerical properties, m (default 0.25 mm).
    nu : float, optional
        Poisson ratio, enters the shear coefficients only (default 0.3).

    Returns
    -------
    SectionProperties
        Heights are measured from the lowest point of the outline.

    Raises
    ------
    ValueError
        For a malformed outline, non-principal centroidal axes, ``nu`` outside
        [0, 0.5) or a grid too coarse to resolve the section.
    """
    pts = np.asarray(outline, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 3:
        raise ValueError(f"outline must have shape (N >= 3, 2), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("outline contains non-finite coordinates")
    if not (grid_m > 0.0 and math.isfinite(grid_m)):
        raise ValueError(f"grid_m must be positive, got {grid_m}")
    if not 0.0 <= nu < 0.5:
        raise ValueError(f"nu must lie in [0, 0.5), got {nu}")

    area, yc, zc, iyy, izz, iyz = _polygon_moments(pts)
    if area <= 0.0:
        raise ValueError("outline encloses no area")
    if abs(iyz) > 1e-6 * math.sqrt(iyy * izz):
        raise ValueError(
            f"centroidal axes are not principal (I_yz = {iyz:.3e} m^4); "
            "the section must be symmetric about a vertical or horizontal line"
        )
    zmin, zmax = float(pts[:, 1].min()), float(pts[:, 1].max())
    upper = pts[pts[:, 1] >= zc]
    lower = pts[pts[:, 1] <= zc]
    head_width = float(upper[:, 0].max() - upper[:, 0].min())
    foot_width = float(lower[:, 0].max() - lower[:, 0].min())

    r = _rasterise(pts, float(grid_m))
    torsion_j = _prandtl_torsion_constant(r)

    fields = _shear_fields(r, nu)
    h = r.h

    def kappa(tau: _FaceField, force: float) -> float:
        tau = tau.minus(fields.tau_t, tau.dot(fields.tau_t, h) / fields.tau_t.dot(fields.tau_t, h))
        return force * force / (r.area * tau.dot(tau, h))  # load through the shear centre

    kappa_v = kappa(fields.tau_v, float(np.sum(fields.tau_v.tz)) * h * h)
    kappa_l = kappa(fields.tau_l, float(np.sum(fields.tau_l.ty)) * h * h)
    # Trefftz shear centre (height relative to the centroid).
    dz_shear = float(np.sum(r.y * fields.omega)) * h * h / fields.i_lateral
    omega_s = fields.omega - dz_shear * r.y  # about the shear centre (y_s = 0 by symmetry)
    omega_s = omega_s - omega_s.mean()
    warping = float(np.sum(omega_s**2)) * h * h

    return SectionProperties(
        area_m2=area,
        height_m=zmax - zmin,
        head_width_m=head_width,
        foot_width_m=foot_width,
        centroid_height_m=zc - zmin,
        i_vertical_m4=izz,
        i_lateral_m4=iyy,
        torsion_constant_m4=torsion_j,
        shear_centre_height_m=zc - zmin + dz_shear,
        shear_coeff_vertical=kappa_v,
        shear_coeff_lateral=kappa_l,
        polar_moment_m4=iyy + izz,
        head_top_height_m=zmax - zmin,
        warping_constant_m6=warping,
    )


@functools.lru_cache(maxsize=1)
def s7_properties() -> SectionProperties:
    """Properties of the S7 rail outline (:func:`s7_outline`), computed once.

    Default grid (0.25 mm) and Poisson ratio 0.3.

    Returns
    -------
    SectionProperties
        SI units.
    """
    return section_properties(s7_outline())


# --------------------------------------------------------------------------------------
# The section split at mid-web (head and foot beams joined by a flexible web)
# --------------------------------------------------------------------------------------

S7_WEB_THICKNESS_M = 5.9e-3
S7_WEB_BOTTOM_M = 8.0e-3  # top of the foot's web fillet
S7_WEB_TOP_M = 47.5e-3  # bottom of the head's web fillet


def clip_outline(outline: np.ndarray, z_cut_m: float, keep_above: bool) -> np.ndarray:
    """The part of a polygon above (or below) the line ``z = z_cut_m`` (Sutherland-Hodgman
    against one half-plane; exact for a section whose cut crosses it once, as a web does)."""
    pts = np.asarray(outline, float)
    sign = 1.0 if keep_above else -1.0
    inside = sign * (pts[:, 1] - z_cut_m) >= 0.0
    out: list[np.ndarray] = []
    n = len(pts)
    for i in range(n):
        a, b = pts[i], pts[(i + 1) % n]
        ia, ib = inside[i], inside[(i + 1) % n]
        if ia:
            out.append(a)
        if ia != ib:
            t = (z_cut_m - a[1]) / (b[1] - a[1])
            out.append(a + t * (b - a))
    res = np.array(out)
    # drop repeated vertices (a vertex on the cut line)
    keep = np.ones(len(res), bool)
    keep[1:] = np.any(np.abs(np.diff(res, axis=0)) > 1e-12, axis=1)
    return res[keep]


@dataclass(frozen=True)
class SplitSection:
    """The S7 section as two beams joined by the web's middle (``flexible_web``).

    ``upper`` (head and the upper half of the web) and ``lower`` (foot and the lower
    half) are each a section of their own; their heights (centroid, shear centre) are
    re-based to the whole rail's foot bottom. The web
    between ``web_bottom_m`` and ``web_top_m`` (above the foot bottom) is a plate of
    ``web_thickness_m`` whose bending lets the head roll and sway on the foot.
    """

    upper: SectionProperties
    lower: SectionProperties
    cut_height_m: float
    web_thickness_m: float
    web_bottom_m: float
    web_top_m: float


def _rebased(p: SectionProperties, dz: float) -> SectionProperties:
    return dataclasses.replace(
        p, centroid_height_m=p.centroid_height_m + dz, shear_centre_height_m=p.shear_centre_height_m + dz,
    )


@functools.lru_cache(maxsize=1)
def s7_split() -> SplitSection:
    """The S7 section cut at mid-web into its head and foot parts (computed once).

    The two parts partition the section, so their areas, their lateral second moments
    and (with the parallel-axis terms) their vertical ones add up to the whole rail's:
    tied rigidly in the vertical plane at the cut they bend vertically as the rail does,
    while laterally and in twist they are joined only through the web plate.
    """
    outline = s7_outline()
    z_cut = 0.5 * (S7_WEB_BOTTOM_M + S7_WEB_TOP_M)
    up = clip_outline(outline, z_cut, keep_above=True)
    lo = clip_outline(outline, z_cut, keep_above=False)
    return SplitSection(
        upper=_rebased(section_properties(up), z_cut),
        lower=section_properties(lo),
        cut_height_m=z_cut,
        web_thickness_m=S7_WEB_THICKNESS_M,
        web_bottom_m=S7_WEB_BOTTOM_M,
        web_top_m=S7_WEB_TOP_M,
    )
