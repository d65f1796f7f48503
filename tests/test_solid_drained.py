"""Drained surface loads: the solvent's chemical potential as a field in the gel (docs/drained.md).

Each check states its tolerance. The measured values (coarse/medium gel meshes) are in docs/drained.md.
"""

from __future__ import annotations

import meshio
import numpy as np
import pytest

from solid import GelMaterial, GelShellSolver, SurfaceLoad

MAT = GelMaterial()
KV = MAT.kT_over_v_pa
THETA = np.linspace(0.0, np.pi, 181)


def flow_like(offset: float = 0.0, drained: bool = True, scale: float = 1.0) -> SurfaceLoad:
    """Upstream pole at 2000 Pa, downstream at 0, a shear towards the downstream pole (Pa)."""
    p = scale * 1000.0 * (1.0 - np.cos(THETA)) + offset
    return SurfaceLoad(THETA, p, scale * 60.0 * np.sin(THETA), drained=drained)


def p2(c):
    return 0.5 * (3.0 * c**2 - 1.0)


@pytest.fixture(scope="module")
def shell_5():
    """A bonded medium shell swollen to pH 5, traction-free (tests restore it, never change it)."""
    solver = GelShellSolver(MAT, level="medium")
    solver.solve(5.0)
    return solver, solver.get_state()


def test_zero_pressure_reproduces_the_traction_free_solver_to_1e_10():
    """A drained load with p = 0 gives the traction-free solution (measured 8e-16 of max |u|) and mu = 0."""
    plain = GelShellSolver(MAT, level="coarse")
    plain.solve(5.0)
    drained = GelShellSolver(MAT, level="coarse")
    drained.solve(5.0, SurfaceLoad(THETA, np.zeros_like(THETA), drained=True))
    u0, u1 = plain.get_state().u, drained.get_state().u
    assert np.abs(u1 - u0).max() <= 1e-10 * np.abs(u0).max()
    assert np.all(drained.get_state().mu == 0.0)
    assert drained.effective_radius() == pytest.approx(plain.effective_radius(), rel=1e-10)


def test_uniform_pressure_changes_nothing_drained_but_shrinks_the_traction_transfer(shell_5):
    """p(x) and p(x) + 5000 Pa: the same drained state (radius to 1e-6 relative; measured ~1e-16).

    The pure-traction transfer of the same two loads differs: the effective radius shrinks by 12.8%
    (1.3130 -> 1.1452 mm; asserted > 5%): a uniform solvent pressure squeezes a gel only if it cannot seep in.
    """
    solver, state = shell_5
    radius = {}
    for drained in (True, False):
        for offset in (0.0, 5000.0):
            solver.set_state(state)
            solver.solve(5.0, flow_like(offset, drained))
            radius[drained, offset] = (solver.effective_radius(), solver.surface_points())
    (r0, x0), (r1, x1) = radius[True, 0.0], radius[True, 5000.0]
    assert abs(r1 / r0 - 1.0) <= 1e-6
    assert np.abs(x1 - x0).max() <= 1e-6 * r0
    traction_change = radius[False, 5000.0][0] / radius[False, 0.0][0] - 1.0
    assert traction_change < -0.05
    solver.set_state(state)


def test_core_carries_the_integrated_surface_traction(shell_5):
    """Axial force on the core (total stress, pore term included) = the solver's surface integral of
    -p n + tau t, to 1e-6 relative (measured ~1e-16). An independent quadrature of the same traction on
    the deformed surface agrees to 1e-5 (measured 2e-6: the tabulated p(theta) has kinks inside the
    facets, which neither Gauss rule integrates exactly)."""
    solver, state = shell_5
    solver.set_state(state)
    solver.solve(5.0, flow_like())
    core, load = solver.core_axial_force(), solver.load_axial_force()
    assert load > 0.0  # pushed downstream
    assert core == pytest.approx(load, rel=1e-6)
    # an independent surface quadrature: F_x = int p 2 pi r dr + int tau t_x 2 pi r ds along the deformed
    # surface (x, r) from the upstream pole, Gauss points on each quadratic facet through its three nodes
    pts = solver.surface_points()
    g, wg = np.polynomial.legendre.leggauss(6)
    s = 0.5 * (g + 1.0)
    total = 0.0
    for k in range(0, len(pts) - 2, 2):
        a, m, b = pts[k], pts[k + 1], pts[k + 2]
        X = np.outer((1 - s) * (1 - 2 * s), a) + np.outer(4 * s * (1 - s), m) + np.outer(s * (2 * s - 1), b)
        dX = np.outer(4 * s - 3, a) + np.outer(4 - 8 * s, m) + np.outer(4 * s - 1, b)
        p, _, tau, _ = solver.get_state().load.evaluate(np.arctan2(X[:, 1], X[:, 0]))
        total += np.sum(0.5 * wg * 2 * np.pi * X[:, 1] * (p * dX[:, 1] + tau * dX[:, 0]))
    assert total == pytest.approx(load, rel=1e-5)
    solver.set_state(state)


def test_half_the_load_gives_half_the_displacement(shell_5):
    """Small drained load P cos(theta), P = 20 and 10 Pa, about the swollen state at pH 5: the response
    is linear to 1% (measured 1.1e-4)."""
    solver, state = shell_5
    du = {}
    for P in (20.0, 10.0):
        solver.set_state(state)
        solver.solve(5.0, SurfaceLoad(THETA, P * np.cos(THETA), drained=True))
        du[P] = solver.get_state().u - state.u
    assert np.linalg.norm(du[10.0] - 0.5 * du[20.0]) <= 0.01 * np.linalg.norm(du[10.0])
    solver.set_state(state)


def linear_sphere_p2_amplitude(material: GelMaterial, pH: float, P: float) -> float:
    """Radial surface displacement amplitude U (units of the radius a) of a free, stress-free swollen gel
    sphere under the small drained pressure p = P P2(cos theta) on its surface: u_r(a) = U P2(cos theta).

    Linearised about the free-swollen state at pH (the reference state of the solver): drained moduli at
    fixed mu from P' = G F' + kappa1 F'^-T (kappa1 = -G at F' = I), G = Nv / lambda0, Lame
    lambda = J h'(J) + h(J), nu = lambda / (2 (lambda + G)) (units kT/v). The network stress
    s = lambda tr(e) I + 2 G e carries the seepage force, div s = grad m, with m = mu / kT the harmonic
    extension of p / (kT/v) (uniform mobility in the linear limit): m = q r^2 P2, q = P / (kT/v) (a = 1).
    The network is traction-free at r = 1 (m = p there). Solution: u = grad(c r^4 P2) (particular,
    c = q / (14 (lambda + 2G))) + A grad(r^2 P2) + B u_B, u_B = (12 nu r^3 P2, (7 - 4 nu) r^3 dP2/dtheta) the
    regular cubic l = 2 Navier solution; s_rr(1) = s_rtheta(1) = 0 give
    B = (14 lambda + 12 G) c / (G (28 + 20 nu)), 2A = -6c - (14 + 4 nu) B, U = -2c - (14 - 8 nu) B.
    """
    lam0 = float(np.cbrt(np.asarray(_free_J(material, pH))))
    J = lam0**3
    h, dh, _ = material.osmotic(J, pH)
    G, lam = material.Nv / lam0, float(dh * J + h)
    nu = lam / (2.0 * (lam + G))
    q = P / material.kT_over_v_pa
    c = q / (14.0 * (lam + 2.0 * G))
    B = (14.0 * lam + 12.0 * G) * c / (G * (28.0 + 20.0 * nu))
    return -2.0 * c - (14.0 - 8.0 * nu) * B


def _free_J(material, pH):
    from solid import free_swelling_stretch

    return free_swelling_stretch(material, pH) ** 3


def test_free_sphere_under_a_p2_pressure_matches_the_linear_drained_solution():
    """The FE surface mode u_r = U P2(cos theta) (least squares over the surface nodes with P0, P2, P4)
    matches the closed form to 2% (measured 0.015% on the medium disk); mu matches q r^2 P2 to 1e-3 of q."""
    P = 10.0
    solver = GelShellSolver(MAT, core="none", level="medium")
    solver.solve(2.0, SurfaceLoad(np.linspace(0.0, np.pi, 721), P * p2(np.cos(np.linspace(0.0, np.pi, 721))),
                                  drained=True))
    X = solver.reference_surface_points() / solver.gel_radius
    x = solver.surface_points() / solver.gel_radius
    c = X[:, 0]  # cos(theta) on the unit sphere
    u_r = np.sum((x - X) * X, axis=1)
    modes = np.column_stack([np.ones_like(c), p2(c), (35 * c**4 - 30 * c**2 + 3) / 8])
    amplitude = np.linalg.lstsq(modes, u_r, rcond=None)[0][1]
    expected = linear_sphere_p2_amplitude(MAT, 2.0, P)
    assert expected < 0.0  # the poles are pushed in
    assert amplitude == pytest.approx(expected, rel=0.02)
    q = P / KV
    nodes = solver.mesh.doflocs
    mu = solver.fields()["mu_over_v"] / KV
    assert np.abs(mu - q * (nodes[0] ** 2 - 0.5 * nodes[1] ** 2)).max() <= 1e-3 * q


def linear_shell_p1_modes(material: GelMaterial, pH: float, P: float, a: float) -> tuple[float, float]:
    """Surface modes (U, V) (units of the outer radius) of the bonded shell a <= r <= 1, homogeneous and
    stress-free at its reference pH, under the small drained pressure p = P cos(theta): u_r(1) = U cos(theta),
    u_theta(1) = -V sin(theta) (u_theta = V dP1/dtheta). The core carries the net force.

    Moduli G, lambda, nu as in ``linear_sphere_p2_amplitude``. m = mu / kT is harmonic with m = p / (kT/v)
    at r = 1 and no flux at r = a: m = q g(r) cos(theta), g = r + a^3 / (2 r^2), q = P / (kT/v) / g(1).
    Every piece is u_r = A r^k P1, u_theta = B r^k dP1/dtheta, with div u = ((k + 2) A - 2 B) r^(k-1) P1,
    s_rr = (lambda ((k + 2) A - 2 B) + 2 G k A) r^(k-1) P1, s_rtheta = G ((k - 1) B + A) r^(k-1) dP1/dtheta.
    Particular (u = grad phi, lap phi = m / (lambda + 2G)): phi = q r^3 P1 / (10 (lambda + 2G)) and
    phi = -q a^3 P1 / (4 (lambda + 2G)). Homogeneous l = 1 Navier solutions: translation (k, A, B) = (0, 1, 1),
    (2, 2 (4 nu - 1), 6 - 4 nu), (-3, -2, 1), (-1, 4 - 4 nu, 3 - 4 nu). Four conditions: u(a) = 0 (both
    components) and a traction-free network at r = 1 (s_rr = s_rtheta = 0; m = p there).
    """
    lam0 = float(np.cbrt(_free_J(material, pH)))
    J = lam0**3
    h, dh, _ = material.osmotic(J, pH)
    G, lam = material.Nv / lam0, float(dh * J + h)
    nu = lam / (2.0 * (lam + G))
    q = P / material.kT_over_v_pa / (1.0 + a**3 / 2.0)
    a1, a2 = q / (10.0 * (lam + 2.0 * G)), -q * a**3 / (4.0 * (lam + 2.0 * G))
    particular = [(2, 3.0 * a1, a1), (-1, 0.0, a2)]
    homogeneous = [(0, 1.0, 1.0), (2, 2.0 * (4.0 * nu - 1.0), 6.0 - 4.0 * nu), (-3, -2.0, 1.0),
                   (-1, 4.0 - 4.0 * nu, 3.0 - 4.0 * nu)]

    def conditions(k, A, B):  # U(a), V(a), s_rr(1), s_rtheta(1)
        return np.array([A * a**k, B * a**k, lam * ((k + 2) * A - 2 * B) + 2 * G * k * A, G * ((k - 1) * B + A)])

    coef = np.linalg.solve(np.column_stack([conditions(*c) for c in homogeneous]),
                           -sum(conditions(*c) for c in particular))
    pieces = particular + [(k, c * A, c * B) for c, (k, A, B) in zip(coef, homogeneous, strict=True)]
    return sum(A for _, A, _ in pieces), sum(B for _, _, B in pieces)


def test_bonded_shell_under_a_p1_pressure_matches_the_linear_drained_solution():
    """The FE surface modes of u_r (on cos theta) and u_theta (on -sin theta) match the closed form to 2%
    (measured on medium 1.0e-4 and 5.4e-5; coarse 1.4e-3, fine 7.6e-6), and the core carries the net
    force -(4/3) pi a^2 P (1e-4; measured 3e-6: the deformed geometry)."""
    P = 10.0
    solver = GelShellSolver(MAT, level="medium")
    theta = np.linspace(0.0, np.pi, 3601)
    solver.solve(2.0, SurfaceLoad(theta, P * np.cos(theta), drained=True))
    X = solver.reference_surface_points() / solver.gel_radius
    d = solver.surface_points() / solver.gel_radius - X
    t = np.arctan2(X[:, 1], X[:, 0])
    u_r = d[:, 0] * np.cos(t) + d[:, 1] * np.sin(t)
    u_t = -d[:, 0] * np.sin(t) + d[:, 1] * np.cos(t)
    U_fe = np.sum(u_r * np.cos(t)) / np.sum(np.cos(t) ** 2)
    V_fe = np.sum(u_t * -np.sin(t)) / np.sum(np.sin(t) ** 2)
    U, V = linear_shell_p1_modes(MAT, 2.0, P, solver.core_radius / solver.gel_radius)
    assert U < 0.0 and V < 0.0  # the high downstream pressure pushes the gel upstream
    assert U_fe == pytest.approx(U, rel=0.02) and V_fe == pytest.approx(V, rel=0.02)
    assert solver.core_axial_force() == pytest.approx(-4.0 / 3.0 * np.pi * solver.gel_radius**2 * P, rel=1e-4)


def test_mu_in_the_undeformed_shell_is_the_harmonic_extension_with_no_flux_into_the_core():
    """Bonded shell at its reference pH (homogeneous, uniform mobility), p = P (1 - cos theta) with
    P = 0.1 Pa (so that the load's own deformation, which changes the mobility by O(P / G), stays below
    1e-5 of P): mu/v = P - P cos(theta) g(r) / g(1), g(r) = r + A^3 / (2 r^2) (g'(A) = 0: no flux into the
    core of radius A = 0.25, lengths in gel radii). Nodal values to 2e-4 of P (measured 4.5e-5; coarse
    3.2e-4, fine 9.9e-6)."""
    P, a = 0.1, 0.25
    solver = GelShellSolver(MAT, level="medium")
    theta = np.linspace(0.0, np.pi, 3601)
    solver.solve(2.0, SurfaceLoad(theta, P * (1.0 - np.cos(theta)), drained=True))
    X = solver.mesh.doflocs
    r = np.hypot(X[0], X[1])
    g = r + a**3 / (2.0 * r**2)
    exact = P - P * (X[0] / r) * g / (1.0 + a**3 / 2.0)
    assert np.abs(solver.fields()["mu_over_v"] - exact).max() <= 2e-4 * P


def test_drained_jacobian_against_finite_differences(shell_5):
    """The (u, mu) Newton matrix, load and seepage coupling included, to 1e-7 of a central difference."""
    solver = GelShellSolver(MAT, level="coarse")
    solver.solve(5.0)
    load = flow_like()
    solver.solve(5.0, load)
    st = solver.get_state()
    z = np.concatenate([st.u, st.mu])
    rng = np.random.default_rng(3)
    d = rng.standard_normal(z.size) * 1e-3
    d[solver.fixed_dofs] = 0.0
    d[st.u.size:] *= 1e-4  # mu is of order p / (kT/v)
    _, K = solver.drained_system(z, 5.0, load)
    rp, _ = solver.drained_system(z + 1e-5 * d, 5.0, load, tangent=False)
    rm, _ = solver.drained_system(z - 1e-5 * d, 5.0, load, tangent=False)
    assert np.linalg.norm((rp - rm) / 2e-5 - K @ d) <= 1e-7 * np.linalg.norm(K @ d)


def test_mu_on_the_wetted_surface_checkpoint_and_vtu(shell_5, tmp_path):
    solver, state = shell_5
    solver.set_state(state)
    load = flow_like()
    solver.solve(5.0, load)
    f = solver.fields()
    theta = np.arctan2(solver.surface_points()[:, 1], solver.surface_points()[:, 0])
    np.testing.assert_allclose(f["mu_over_v"][solver.surface_nodes], load.evaluate(theta)[0], rtol=1e-12,
                               atol=1e-9)
    assert f["mu_over_v"].min() >= -1e-6 and f["mu_over_v"].max() <= 2000.0 + 1e-6  # harmonic: bounded by p
    # the checkpoint carries mu; restoring it is a converged drained state (no Newton step needed)
    saved = solver.get_state()
    solver.set_state(state)
    assert np.all(solver.get_state().mu == 0.0)
    solver.set_state(saved)
    info = solver.solve(5.0, saved.load)
    assert info.newton_iterations == 0
    path = tmp_path / "gel.vtu"
    solver.write_vtu(path)
    np.testing.assert_allclose(meshio.read(path).point_data["mu_over_v"], f["mu_over_v"], rtol=1e-12)
    solver.set_state(state)


def test_drained_flag_is_validated_and_kept_by_blending():
    load = SurfaceLoad.uniform(100.0, drained=True)
    assert load.blend(None, 0.5).drained and not SurfaceLoad.uniform(1.0).drained
    assert SurfaceLoad.uniform(1.0).blend(load, 0.5).drained
    assert not load.blend(SurfaceLoad.uniform(1.0), 0.5).drained
    with pytest.raises(ValueError, match="drained"):
        SurfaceLoad(THETA, THETA, drained="yes")


def test_committed_convergence_table_is_reproduced_and_converges():
    """benchmarks/drained_convergence.csv (scripts/drained_convergence.py): the coarse row rerun here gives
    the committed numbers to 1e-8 relative, and every quantity's difference to the finest level shrinks
    from coarse to medium to fine."""
    import csv
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    path = root / "benchmarks" / "drained_convergence.csv"
    assert path.is_file(), "benchmarks/drained_convergence.csv is missing: run scripts/drained_convergence.py"
    spec = importlib.util.spec_from_file_location("drained_convergence", root / "scripts" / "drained_convergence.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    with open(path, newline="") as fh:
        rows = {r["level"]: r for r in csv.DictReader(fh)}
    assert list(rows) == ["coarse", "medium", "fine", "xfine"]
    coarse = script.solve_level("coarse")
    for q in script.QUANTITIES:
        assert coarse[q] == pytest.approx(float(rows["coarse"][q]), rel=1e-8), q
        errors = [abs(float(rows[level][f"{q}_err_finest"])) for level in ("coarse", "medium", "fine")]
        assert errors[0] > errors[1] > errors[2], (q, errors)


def test_a_drained_state_round_trips_through_its_arrays():
    """The saved state (a resumed stage's continuation) keeps the chemical potential and the drained flag exactly."""
    from solid import SolidState

    solver = GelShellSolver(MAT, level="coarse")
    solver.solve(5.0, flow_like())
    state = solver.get_state()
    assert state.mu is not None and np.abs(state.mu).max() > 0
    back = SolidState.from_arrays(state.to_arrays(), dofs=state.u.size)
    assert np.array_equal(back.u, state.u) and np.array_equal(back.mu, state.mu)
    assert back.load.drained and np.array_equal(back.load.pressure_pa, state.load.pressure_pa)
    with pytest.raises(ValueError, match="load_drained"):
        SolidState.from_arrays({**state.to_arrays(), "load_drained": np.asarray(0.5)}, dofs=state.u.size)
