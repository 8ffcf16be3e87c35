"""Energy function: V at the SEP, exact derivative vs flows, the neglected cross terms, the Omega
matrix vs an independent NumPy construction, Gamma (27), r_max, eq. (44)-(45) and (49)."""

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

import energyfn
from energyfn.analysis.energy import energy_function, stability_index
from helpers import write_case


@pytest.fixture(scope="module")
def E1(model1, sep1):
    return energy_function(model1, sep1, kind="paper")


def _perturbed(sep, rng, da=0.3, dw=0.02):
    x = sep.x.copy()
    N = x.size // 2
    x[:N] += rng.uniform(-da, da, N)
    x[N:] += rng.uniform(-dw, dw, N)
    return x


def test_V_zero_at_sep_and_parts_add_up(E1, sep1):
    p = E1.parts(sep1.x)
    assert all(abs(v) < 1e-14 for v in p.values())
    rng = np.random.default_rng(0)
    x = _perturbed(sep1, rng)
    p = E1.parts(x)
    assert np.isclose(p["V"], p["V_KL"] + p["V_PL"] + p["V_KM"] + p["V_PM"])
    # kinetic energies (21) by hand
    ob = 120 * np.pi
    assert np.isclose(p["V_KL"], ob / 2 * (x[4] ** 2 / 20 + x[5] ** 2 / 25))
    assert np.isclose(p["V_KM"], ob / 2 * (1.0 * x[6] ** 2 + 1.5 * x[7] ** 2))


def test_exact_Vdot_matches_finite_differences_along_the_flow(model1, sep1, E1):
    rng = np.random.default_rng(1)
    for _ in range(3):
        x0 = _perturbed(sep1, rng)
        rhs = lambda t, x: model1.eval_f(x, sep1.p, sep1.iref, sep1.net)  # noqa: E731
        def cd(h):
            fwd = solve_ivp(rhs, (0, h), x0, rtol=1e-13, atol=1e-15, method="DOP853").y[:, -1]
            bwd = solve_ivp(rhs, (0, -h), x0, rtol=1e-13, atol=1e-15, method="DOP853").y[:, -1]
            return (E1.V(fwd) - E1.V(bwd)) / (2 * h)

        h = 4e-5
        fd = (4 * cd(h / 2) - cd(h)) / 3            # Richardson: O(h^4)
        assert abs(E1.Vdot(x0)["exact"] - fd) < 1e-6 * (1 + abs(fd))


def test_exact_minus_paper_is_the_closed_form_cross_terms(model1, sep1, E1):
    """NOTES 3: Vdot = (25) + (26) - omega_b [sum g_LMij w_Mj + sum g_MLij w_Lj]."""
    rng = np.random.default_rng(2)
    ob = model1.omega_b
    for _ in range(3):
        x = _perturbed(sep1, rng)
        ex = dict(zip(("g_L", "g_LL", "g_LM", "d_L", "d_LL", "d_LM", "D_L", "D_LM", "g_M",
                       "g_MM", "g_ML"), (np.asarray(v) for v in
                                         model1.expanded(x, sep1.p, sep1.iref, sep1.net))))
        wL, wM = x[4:6], x[6:8]
        cross = -ob * (np.sum(ex["g_LM"] * wM[None, :]) + np.sum(ex["g_ML"] * wL[None, :]))
        v = E1.Vdot(x)
        assert np.isclose(v["exact"] - v["paper"], cross, rtol=1e-9, atol=1e-12)
        assert np.isclose(v["neglected"], cross, rtol=1e-9, atol=1e-12)
        assert np.isclose(v["paper"] - v["paper32"], v["G_term"])


def _numpy_D(model, sep, delta):
    """D_L, D_LM from (16b), (19c) by scalar loops over the reduced matrices."""
    rn = model.network
    n, m = model.n, model.m
    Z, KLM, KLg = rn.Z, rn.K_LM, rn.K_Lg
    Id, Iq = sep.iref[:n], sep.iref[n:]
    U = sep.p[4 * n + m:4 * n + 2 * m]
    Ug = sep.p[-1]
    dL, dM = delta[:n], delta[n:]
    A = lambda i, j: Z[i, j].real * Iq[j] + Z[i, j].imag * Id[j]  # noqa: E731
    B = lambda i, j: Z[i, j].real * Id[j] - Z[i, j].imag * Iq[j]  # noqa: E731
    DL = np.zeros((n, n))
    DLM = np.zeros((n, m))
    for i in range(n):
        dLi = -Ug * (KLg[i].imag * np.sin(dL[i]) + KLg[i].real * np.cos(dL[i]))
        s = dLi
        for j in range(n):
            if j != i:
                dll = A(i, j) * np.sin(dL[i] - dL[j]) + B(i, j) * np.cos(dL[i] - dL[j])
                DL[i, j] = -dll
                s += dll
        for j in range(m):
            dlm = -U[j] * (KLM[i, j].imag * np.sin(dL[i] - dM[j])
                           + KLM[i, j].real * np.cos(dL[i] - dM[j]))
            DLM[i, j] = dlm
            s += dlm
        DL[i, i] = s
    return DL, DLM


def test_omega_matrix_vs_numpy_construction(model1, sep1, E1):
    rng = np.random.default_rng(3)
    n = 2
    KP, KI, D = sep1.p[2 * n:3 * n], sep1.p[3 * n:4 * n], sep1.p[-3:-1]
    Lam = np.diag(model1.omega_b * KP / KI)
    for _ in range(3):
        delta = sep1.delta + rng.uniform(-1, 1, 4)
        DL, DLM = _numpy_D(model1, sep1, delta)
        Mref = Lam @ DL + (Lam @ DL).T - (Lam @ DLM) @ np.diag(1 / D) @ (Lam @ DLM).T / 2
        assert np.allclose(E1.M(delta), Mref, atol=1e-10)
        assert np.isclose(E1.lambda_min(delta), np.linalg.eigvalsh(Mref)[0])
        # eq. (44): M = Lam D~_L + D~_L' Lam + (45), with D_L = D~_L + diag(sum_j d_LMij)
        Dt = DL - np.diag(DLM.sum(1))
        T = E1.omega_terms(np.concatenate([delta, np.zeros(4)]))["gfm_term"]
        assert np.allclose(Lam @ Dt + Dt.T @ Lam + T, Mref, atol=1e-10)


def test_gamma_atan2_form_and_rmax(model1, sep1, E1):
    rng = np.random.default_rng(4)
    rn = model1.network
    Id, Iq = sep1.iref[:2], sep1.iref[2:]
    x = _perturbed(sep1, rng, da=0.5)
    t = E1.omega_terms(x)
    dL, dLs = x[:2], sep1.delta[:2]
    G = np.zeros(2)
    for i in range(2):
        for j in range(2):
            if i != j:
                A = rn.Z[i, j].real * Iq[j] + rn.Z[i, j].imag * Id[j]
                B = rn.Z[i, j].real * Id[j] - rn.Z[i, j].imag * Iq[j]
                phi = np.arctan2(B, A)                                   # erratum 5
                G[i] += 2 * np.hypot(A, B) * np.sin((dL[j] - dLs[j]) / 2) * np.sin(
                    dL[i] - (dLs[j] + dL[j]) / 2 + phi)
    assert np.allclose(t["Gamma"].ravel(), G, atol=1e-12)
    assert np.linalg.norm(G) <= t["Gamma_bound"] + 1e-12            # (38)
    lam = np.linalg.eigvalsh(t["M"])[0]
    assert np.isclose(E1.r_max(x), 2 * np.linalg.norm(G) / lam)
    assert E1.r_max(sep1.x) == 0.0


def test_pll_ratio_bound_is_where_omega_loses_the_sep(model1, sep1, E1):
    """(49): with a common ratio lambda = K_P/K_I, M(delta^s) > 0 iff lambda < bound."""
    lam_b = E1.pll_ratio_bound()
    assert np.isfinite(lam_b) and lam_b > 0
    for factor, inside in ((0.98, True), (1.02, False)):
        KP = factor * lam_b * np.array([20.0, 25.0])
        p = model1.params({"gfl.KP": KP.tolist()})
        sep = energyfn.find_sep(model1, p=p, require_stable=False)
        assert np.allclose(sep.delta, sep1.delta)        # K_P does not move the SEP
        E = energy_function(model1, sep, kind="paper")
        assert (E.lambda_min(sep.delta) > 0) is inside


def test_single_gfm_energy_is_the_classical_swing_energy(tmp_path):
    case = energyfn.load_case(write_case(tmp_path, gfm_buses=(2,)))
    model = energyfn.build_model(case)
    sep = energyfn.find_sep(model)
    E = energy_function(model, sep, kind="paper")
    g = case.gfm[0]

    def Pe(d):
        x = np.array([d, 0.0])
        return float(model.outputs(x, sep.p, sep.iref, sep.net)[3])

    for d, w in ((0.4, 0.01), (-0.3, -0.02), (1.5, 0.0)):
        W = model.omega_b * g.J * w**2 / 2 + quad(lambda s: Pe(s) - g.P, sep.delta[0], d)[0]
        assert np.isclose(E.V(np.array([d, w])), W, rtol=1e-9, atol=1e-12)
    # V_cr in closed form: the UEP mirrors the SEP about phi
    rn = model.network
    Gg, Bg = rn.Y_Mgt[0].real, rn.Y_Mgt[0].imag
    phi = np.arctan2(Bg, Gg)
    du = 2 * phi - sep.delta[0]
    du = sep.delta[0] + (du - sep.delta[0] + np.pi) % (2 * np.pi) - np.pi
    Vcr_closed = quad(lambda s: Pe(s) - g.P, sep.delta[0], du)[0]
    ce = energyfn.critical_energy(model, sep, boundary=True, energy=energy_function(model, sep, kind="paper"))
    assert ce.uep is not None and ce.uep.type == 1
    assert abs(ce.uep.delta[0] - du) < 1e-9
    assert np.isclose(ce.value, Vcr_closed, rtol=1e-9)
    assert ce.V_boundary is None and ce.active == "uep"
    assert any("no GFL" in m for m in ce.messages)


def test_stability_index():
    assert stability_index(0.0, 7.0) == 1.0
    assert np.isclose(stability_index(7.709, 7.877), (7.877 - 7.709) / 7.877)
    with pytest.raises(energyfn.NumericalError):
        stability_index(float("nan"), 7.0)


def test_differenced_hessian_equals_the_symbolic_one(model1, sep1):
    """Above HESSIAN_MAX_N inverters the Hessian of V(delta, 0) is differenced from the
    exact gradient; on the bundled case it equals the AD Hessian."""
    from dataclasses import replace as dc_replace

    E = energy_function(model1, sep1, kind="paper")
    E_fd = dc_replace(E, fns=dc_replace(E.fns, hess_V_delta=None))
    for d in (sep1.delta, sep1.delta + np.array([0.3, -0.2, 0.5, 1.0])):
        H, H_fd = E.hess_V_delta(d), E_fd.hess_V_delta(d)
        assert np.max(np.abs(H - H_fd)) < 1e-6 * (1 + np.max(np.abs(H)))
