"""The CasADi model: AD Jacobians vs finite differences, phasor form vs the paper's expanded
formulas (12a)/(12b), and vs direct phasor arithmetic on the full (unreduced) network."""

import numpy as np
import pytest

import energyfn
from energyfn.network.reduction import build_ybus
from helpers import write_case

LAYOUTS = [((2, 8), (6, 3)), ((), (6, 3)), ((2, 8, 14), ()), ((2,), (6,)),
           ((2, 8, 10, 13), (6, 3, 12))]


@pytest.fixture(scope="module", params=LAYOUTS, ids=lambda l: f"n{len(l[0])}m{len(l[1])}")
def adhoc_model(request, tmp_path_factory):
    gfl, gfm = request.param
    p = write_case(tmp_path_factory.mktemp("c"), gfl_buses=gfl, gfm_buses=gfm)
    return energyfn.build_model(energyfn.load_case(p))


def _random_point(model, rng):
    x = np.concatenate([rng.uniform(-1.5, 1.5, model.N), rng.uniform(-0.05, 0.05, model.N)])
    iref = np.concatenate([rng.uniform(0.2, 0.8, model.n), rng.uniform(-0.4, 0.1, model.n)])
    return x, iref


def test_jacobians_vs_central_differences(adhoc_model):
    m = adhoc_model
    rng = np.random.default_rng(3)
    x, iref = _random_point(m, rng)
    p, net = m.p0, m.net0
    Jx = np.asarray(m.jac_x(x, p, iref, net))
    Jp = np.asarray(m.jac_p(x, p, iref, net))
    h = 1e-6
    fd_x = np.column_stack([(m.eval_f(x + h * e, p, iref) - m.eval_f(x - h * e, p, iref)) / (2 * h)
                            for e in np.eye(x.size)])
    fd_p = np.column_stack([(m.eval_f(x, p + h * e, iref) - m.eval_f(x, p - h * e, iref)) / (2 * h)
                            for e in np.eye(p.size)])
    scale = 1 + np.abs(Jx).max()
    assert np.max(np.abs(Jx - fd_x)) < 1e-6 * scale
    assert np.max(np.abs(Jp - fd_p)) < 1e-6 * (1 + np.abs(Jp).max())


def test_phasor_model_equals_expanded_formulas(adhoc_model):
    m = adhoc_model
    rng = np.random.default_rng(4)
    pp = m.p0
    n, M = m.n, m.m
    ob = m.omega_b
    for _ in range(3):
        x, iref = _random_point(m, rng)
        out = m.outputs(x, pp, iref, m.net0)
        u_q, P_M, du_q = (np.asarray(out[k]).ravel() for k in (1, 3, 8))
        ex = dict(zip(("g_L", "g_LL", "g_LM", "d_L", "d_LL", "d_LM", "D_L", "D_LM", "g_M",
                       "g_MM", "g_ML"), (np.asarray(v) for v in m.expanded(x, pp, iref, m.net0))))
        wL, wM = x[m.sl_wL], x[m.sl_wM]
        if n:
            # (12a): u_q = g_L - sum_j g_LLij - sum_j g_LMij
            uq_paper = ex["g_L"].ravel() - ex["g_LL"].sum(1) - (ex["g_LM"].sum(1) if M else 0)
            assert np.allclose(u_q, uq_paper, atol=1e-12)
            # (14): du_q/dt = -omega_b (D_L w_L - D_LM w_M)
            rhs = ex["D_L"] @ wL - (ex["D_LM"] @ wM if M else 0)
            assert np.allclose(du_q, -ob * rhs, atol=1e-9)
        if M:
            # (12b)/(17): P_ref - P_M = g_M - sum_j g_MMij - sum_j g_MLij
            rhs = ex["g_M"].ravel() - ex["g_MM"].sum(1) - (ex["g_ML"].sum(1) if n else 0)
            assert np.allclose(pp[4 * n:4 * n + M] - P_M, rhs, atol=1e-12)


def test_phasor_model_equals_full_network_arithmetic(adhoc_model):
    """Solve the unreduced network: GFM/slack voltages imposed, GFL currents injected."""
    m = adhoc_model
    case = m.case
    rng = np.random.default_rng(5)
    x, iref = _random_point(m, rng)
    out = m.outputs(x, m.p0, iref, m.net0)
    u_q, P_M = np.asarray(out[1]).ravel(), np.asarray(out[3]).ravel()
    full = build_ybus(case)
    Y = full.Y.toarray()
    n, M = m.n, m.m
    dL, dM = x[:n], x[n:n + M]
    gfl_idx, gfm_idx, sl = full.alpha[:n], full.alpha[n:n + M], full.alpha[-1]
    fixed = np.concatenate([gfm_idx, [sl]]).astype(int)
    free = np.array([k for k in range(Y.shape[0]) if k not in set(fixed.tolist())])
    u_fixed = np.concatenate([[g.U * np.exp(1j * d) for g, d in zip(case.gfm, dM)],
                              [case.slack.U]])
    inj = np.zeros(Y.shape[0], complex)
    inj[gfl_idx] = (iref[:n] + 1j * iref[n:]) * np.exp(1j * dL)
    u = np.zeros(Y.shape[0], complex)
    u[fixed] = u_fixed
    u[free] = np.linalg.solve(Y[np.ix_(free, free)], inj[free] - Y[np.ix_(free, fixed)] @ u_fixed)
    i = Y @ u
    uq_direct = (u[gfl_idx] * np.exp(-1j * dL)).imag
    PM_direct = (u[gfm_idx] * np.conj(i[gfm_idx])).real
    assert np.allclose(u_q, uq_direct, atol=1e-11)
    assert np.allclose(P_M, PM_direct, atol=1e-11)


def test_pll_derivative_term_is_time_derivative_of_uq(model1):
    """du_q/dt in (10) equals d/dt u_q(delta(t)) with delta' = omega_b omega (finite difference)."""
    m = model1
    rng = np.random.default_rng(6)
    x, iref = _random_point(m, rng)
    N, ob = m.N, m.omega_b
    out = m.outputs(x, m.p0, iref, m.net0)
    du_q = np.asarray(out[8]).ravel()
    h = 1e-7
    xp, xm = x.copy(), x.copy()
    xp[:N] += h * ob * x[N:]
    xm[:N] -= h * ob * x[N:]
    fd = (np.asarray(m.outputs(xp, m.p0, iref, m.net0)[1]).ravel()
          - np.asarray(m.outputs(xm, m.p0, iref, m.net0)[1]).ravel()) / (2 * h)
    assert np.allclose(du_q, fd, atol=1e-6)


def test_model_is_parametric(model1, sep1):
    """One build serves every parameter value: D only changes the GFM rows of f."""
    x = sep1.x.copy()
    x[model1.sl_wM] = [0.01, -0.02]
    f0 = model1.eval_f(x, model1.p0, sep1.iref)
    f1 = model1.eval_f(x, model1.params({"gfm.D": [10, 10.5]}), sep1.iref)
    diff = f1 - f0
    assert np.allclose(diff[:-2], 0)
    assert np.allclose(diff[-2:], [-(10 - 3) * 0.01 / 1.0, -(10.5 - 3.5) * -0.02 / 1.5])
    assert model1.state_names == ("delta_L1", "delta_L2", "delta_M1", "delta_M2",
                                  "omega_L1", "omega_L2", "omega_M1", "omega_M2")


def test_with_params_shares_the_symbolic_model(model1):
    """A parameter copy reuses the CasADi Functions and equals a fresh build numerically."""
    m2 = model1.with_params({"gfm.D": [10, 10.5], "gfl.KP": 0.3})
    assert m2.f is model1.f and m2.memo is model1.memo
    fresh = energyfn.build_model(model1.case.with_params({"gfm.D": [10, 10.5], "gfl.KP": 0.3}))
    assert np.array_equal(m2.p0, fresh.p0)
    s2, s3 = energyfn.find_sep(m2), energyfn.find_sep(fresh)
    assert np.allclose(s2.x, s3.x) and np.allclose(s2.eigenvalues, s3.eigenvalues)
    assert model1.p0[model1.param_index("gfm1.D")[0]] == 3.0     # the original is untouched


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-np.pi, np.pi), min_size=4, max_size=4),
       st.lists(st.floats(-0.2, 0.2), min_size=4, max_size=4))
def test_property_phasor_equals_expanded(model1, sep1, angles, omegas):
    """For any state: (12a), (12b) and (14) equal the phasor model to machine precision."""
    x = np.array(angles + omegas)
    out = model1.outputs(x, model1.p0, sep1.iref, model1.net0)
    u_q, P_M, du_q = (np.asarray(out[k]).ravel() for k in (1, 3, 8))
    ex = [np.asarray(v) for v in model1.expanded(x, model1.p0, sep1.iref, model1.net0)]
    g_L, g_LL, g_LM, _, _, _, D_L, D_LM, g_M, g_MM, g_ML = ex[:11]
    assert np.allclose(u_q, g_L.ravel() - g_LL.sum(1) - g_LM.sum(1), atol=1e-12)
    assert np.allclose(model1.p0[8:10] - P_M, g_M.ravel() - g_MM.sum(1) - g_ML.sum(1), atol=1e-12)
    assert np.allclose(du_q, -model1.omega_b * (D_L @ x[4:6] - D_LM @ x[6:8]), atol=1e-9)


@pytest.mark.parametrize("name", ["ieee14_mixed", "ieee39_mixed"])
def test_numpy_reference_rhs_equals_the_casadi_model(name):
    """reference.numpy_rhs (plain NumPy, written from the paper's equations apart from the
    CasADi phasor form) gives the same f far from the SEP."""
    from energyfn.model.reference import numpy_rhs

    model = energyfn.build_model(energyfn.load_case(name))
    sep = energyfn.find_sep(model)
    rhs = numpy_rhs(model.network, model.p0, sep.iref, model.omega_b)
    rng = np.random.default_rng(4)
    for _ in range(10):
        x = sep.x + np.concatenate([rng.uniform(-1, 1, model.N), rng.uniform(-0.05, 0.05, model.N)])
        ref = rhs(0.0, x)
        f = model.eval_f(x, model.p0, sep.iref, model.net0)
        assert np.max(np.abs(f - ref)) <= 1e-10 * (1 + np.max(np.abs(ref)))
