"""Creeping flow past a sphere on the axis of a pipe by Taylor-Hood finite elements (scikit-fem).

An independent reference for the fluid side's creeping-flow check: a different method (Galerkin P2/P1
on a mapped triangular mesh) from OpenFOAM's finite volumes, for the same geometry. It solves the
axisymmetric Stokes equations in the meridian half plane (x along the axis, r >= 0) with Poiseuille
velocity profiles at both ends, no slip on the wall and the sphere, u_r = 0 on the axis, and returns
the axial force on the sphere from the discrete residual (the consistent reaction force, which is
more accurate than integrating the traction of the P2/P1 fields over the surface).

    python tests/stokes_reference.py          # K = F / (6 pi mu a U_max) at a/R = 0.5 by mesh level
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from skfem import Basis, BilinearForm, ElementTriP1, ElementTriP2, ElementVector, MeshTri, condense, solve
from skfem.helpers import ddot, sym_grad

__all__ = ["StokesDrag", "sphere_in_pipe_mesh", "stokes_sphere_drag", "haberman_sayre_poiseuille"]


def haberman_sayre_poiseuille(ratio: float) -> float:
    """K_P of a fixed sphere in Poiseuille flow (Haberman & Sayre 1958): F = 6 pi mu a U_max K_P."""
    lam = ratio
    return (1 - 2 / 3 * lam**2 - 0.20217 * lam**5) / (
        1 - 2.1050 * lam + 2.0865 * lam**3 - 1.7068 * lam**5 + 0.72603 * lam**6
    )


def _graded(n: int, ratio: float) -> NDArray:
    """n + 1 points in [0, 1], geometric cell sizes with last/first = ratio."""
    if n == 1 or ratio == 1.0:
        return np.linspace(0.0, 1.0, n + 1)
    q = ratio ** (1.0 / (n - 1))
    h = q ** np.arange(n)
    return np.concatenate([[0.0], np.cumsum(h) / h.sum()])


def sphere_in_pipe_mesh(a: float, R: float, upstream: float, downstream: float, n: int) -> tuple[MeshTri, dict]:
    """A mapped triangular mesh of the meridian half plane around the sphere, and its boundary facets.

    Three structured zones share their node columns: the pipe upstream of the sphere, the annulus over
    the sphere (sphere nodes at equal polar angles, the rows blended towards equal x at the wall), and
    the pipe downstream. ``n`` cells along the sphere's half circle; the other counts follow.
    """
    n_t = n
    n_r = max(4, n // 2)
    eta = _graded(n_r, 4.0)  # finer at the sphere / axis
    h_pole = math.pi * a / n_t  # cell size at the sphere
    n_up = max(4, int(math.ceil(n_t * upstream / (math.pi * a) / 3)))
    n_dn = max(4, int(math.ceil(n_t * downstream / (math.pi * a) / 3)))
    # upstream x from -a - upstream to -a, fine near the sphere
    xu = -a - upstream * _graded(n_up, min(upstream / h_pole / n_up, 50.0))[::-1]
    xd = a + downstream * _graded(n_dn, min(downstream / h_pole / n_dn, 50.0))
    t = np.linspace(0.0, math.pi, n_t + 1)
    cols: list[NDArray] = []  # each column: (n_r + 1, 2) points from the axis or sphere to the wall
    for x in xu[:-1]:
        cols.append(np.column_stack([np.full(n_r + 1, x), eta * R]))
    for tj in t:
        xs, rs = -a * math.cos(tj), a * math.sin(tj)
        xw = -a + 2 * a * tj / math.pi
        x = (1 - eta) * xs + eta * xw
        cols.append(np.column_stack([x, rs + eta * (R - rs)]))
    for x in xd[1:]:
        cols.append(np.column_stack([np.full(n_r + 1, x), eta * R]))
    P = np.vstack(cols)
    nc, m = len(cols), n_r + 1
    idx = np.arange(nc * m).reshape(nc, m)
    tris = []
    for i in range(nc - 1):
        for j in range(n_r):
            a0, a1, b0, b1 = idx[i, j], idx[i, j + 1], idx[i + 1, j], idx[i + 1, j + 1]
            tris += [(a0, b0, b1), (a0, b1, a1)]
    mesh = MeshTri(P.T.copy(), np.array(tris).T.copy())
    # the two pole points are shared by columns that start on the axis and on the sphere: merge duplicates
    mesh = _merge_duplicates(mesh)
    tol = 1e-9 * R
    fx = mesh.p[:, mesh.facets].mean(axis=1)
    bnd = mesh.boundary_facets()
    on = {
        "inlet": bnd[np.abs(fx[0, bnd] - (-a - upstream)) < tol],
        "outlet": bnd[np.abs(fx[0, bnd] - (a + downstream)) < tol],
        "wall": bnd[np.abs(fx[1, bnd] - R) < tol],
        "axis": bnd[(np.abs(fx[1, bnd]) < tol) & (np.abs(fx[0, bnd]) > a - tol)],
    }
    taken = np.concatenate(list(on.values()))
    on["sphere"] = np.setdiff1d(bnd, taken)
    return mesh, on


def _merge_duplicates(mesh: MeshTri) -> MeshTri:
    p = mesh.p.T
    key = np.round(p / (np.abs(p).max() * 1e-10)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    t = inverse.ravel()[mesh.t]
    keep = (t[0] != t[1]) & (t[1] != t[2]) & (t[0] != t[2])  # drop triangles collapsed on the axis
    return MeshTri(p[first].T.copy(), t[:, keep].copy())


@dataclass(frozen=True)
class StokesDrag:
    """Axial force on the sphere (N, full 360 degrees) and its Haberman-Sayre normalisation."""

    force_n: float
    u_max_ms: float
    k: float  # F / (6 pi mu a U_max)
    wall_force_n: float  # viscous force on the pipe wall over the whole length (momentum check)
    pressure_drop_pa: float  # mean inlet minus mean outlet pressure
    triangles: int
    dofs: int


def stokes_sphere_drag(
    a: float, R: float, *, upstream: float, downstream: float, n: int = 32, mu: float = 1e-3, u_max: float = 1e-3
) -> StokesDrag:
    """Solve the creeping flow past the sphere and return the axial force on it."""
    mesh, facets = sphere_in_pipe_mesh(a, R, upstream, downstream, n)
    eu = ElementVector(ElementTriP2())
    bu = Basis(mesh, eu, intorder=5)
    bp = Basis(mesh, ElementTriP1(), intorder=5)

    @BilinearForm
    def viscous(u, v, w):
        r = w.x[1]
        return (2 * mu * ddot(sym_grad(u), sym_grad(v)) + 2 * mu * u[1] * v[1] / r**2) * r

    @BilinearForm
    def divergence(u, q, w):
        r = w.x[1]
        div_u = u.grad[0][0] + u.grad[1][1] + u[1] / r
        return div_u * q * r

    A = viscous.assemble(bu)
    B = divergence.assemble(bu, bp)
    from scipy.sparse import bmat

    K = bmat([[A, -B.T], [-B, None]], format="csr")
    nu, npr = bu.N, bp.N
    # Dirichlet data: Poiseuille u_x at both ends, no slip on wall and sphere, u_r = 0 on the axis
    x = np.zeros(nu + npr)
    ends = np.concatenate([facets["inlet"], facets["outlet"]])
    d_ends = bu.get_dofs(ends)
    d_wall = bu.get_dofs(facets["wall"])
    d_sph = bu.get_dofs(facets["sphere"])
    d_axis = bu.get_dofs(facets["axis"])
    ux_end = d_ends.nodal["u^1"], d_ends.facet["u^1"]
    r_end = np.concatenate([bu.doflocs[1, ux_end[0]], bu.doflocs[1, ux_end[1]]])
    ux_dofs = np.concatenate(ux_end)
    x[ux_dofs] = u_max * (1 - (r_end / R) ** 2)
    fixed = np.unique(np.concatenate([
        d_ends.all(), d_wall.all(), d_sph.all(), d_axis.all("u^2"),
        [nu + int(np.argmin(np.hypot(bp.doflocs[0] - (a + downstream), bp.doflocs[1])))],  # p = 0 at one point
    ]))
    sol = solve(*condense(K, np.zeros(nu + npr), x=x, D=fixed))
    residual = K @ sol  # reaction forces at the fixed DOFs (weight r: times 2 pi for the full ring)
    sph_x = np.concatenate([d_sph.nodal["u^1"], d_sph.facet["u^1"]])
    wall_x = np.concatenate([d_wall.nodal["u^1"], d_wall.facet["u^1"]])
    # the residual is the force of the boundary on the fluid: the fluid pushes the sphere with minus that
    force = -2 * math.pi * float(residual[sph_x].sum())
    wall = -2 * math.pi * float(residual[wall_x].sum())
    p = sol[nu:]
    xi, xo = -a - upstream, a + downstream
    pin = _end_mean(bp, p, xi, R)
    pout = _end_mean(bp, p, xo, R)
    return StokesDrag(force_n=force, u_max_ms=u_max, k=force / (6 * math.pi * mu * a * u_max), wall_force_n=wall,
                      pressure_drop_pa=pin - pout, triangles=int(mesh.t.shape[1]), dofs=int(nu + npr))


def _end_mean(bp: Basis, p: NDArray, x_end: float, R: float) -> float:
    """Area-weighted mean pressure on an end section (P1 nodes on the line x = x_end)."""
    on = np.nonzero(np.abs(bp.doflocs[0] - x_end) < 1e-9 * R)[0]
    order = np.argsort(bp.doflocs[1, on])
    r, pv = bp.doflocs[1, on][order], p[on][order]
    return float(np.trapezoid(pv * r, r) / np.trapezoid(r, r))


def main() -> None:
    R = 1.7e-3
    a = 0.5 * R
    kp = haberman_sayre_poiseuille(0.5)
    print(f"Haberman-Sayre K_P(0.5) = {kp:.4f}")
    print("| n | triangles | DOFs | K | K/K_P | momentum balance |")
    print("|---|---|---|---|---|---|")
    for n in (16, 32, 64, 128):
        d = stokes_sphere_drag(a, R, upstream=6e-3, downstream=15e-3, n=n)
        balance = (d.force_n + d.wall_force_n) / (d.pressure_drop_pa * math.pi * R**2)
        print(f"| {n} | {d.triangles} | {d.dofs} | {d.k:.4f} | {d.k / kp:.4f} | {balance:.5f} |")


if __name__ == "__main__":
    main()
