"""Network: Y-bus against a solved power flow, Kron reduction against the full linear system."""

import numpy as np
import pytest

import energyfn
from energyfn.network.reduction import build_ybus, derived_matrices, kron_reduce, reduce
from helpers import MODELS


def test_ybus_reproduces_published_power_flow(case1):
    """S = V conj(Y V) at the published case14 solution equals generation minus load.

    Independent of our branch model: the published voltages come from MATPOWER's solution.
    The data carry Vm to 3 and Va to 2 decimals, which bounds the agreement.
    """
    import matpowercaseframes as mcf

    net = case1.network
    Y = build_ybus(case1).Y.toarray() - np.diag((net.Pd - 1j * net.Qd) / 100)  # no load shunts
    cf = mcf.CaseFrames(str(MODELS / "case14.m"))
    V = cf.bus["VM"].values * np.exp(1j * np.deg2rad(cf.bus["VA"].values))
    S = V * np.conj(Y @ V)
    Sg = np.zeros(14, complex)
    for b, pg, qg in zip(net.gen_bus, net.gen_Pg, net.gen_Qg):
        Sg[b - 1] += pg + 1j * qg
    Snet = (Sg - (net.Pd + 1j * net.Qd)) / 100
    assert np.max(np.abs(S.real - Snet.real)) < 5e-3
    assert np.max(np.abs(S.imag - Snet.imag)) < 5e-2
    # and a wrong tap side would not pass: put the 4-7 tap on the to side
    Yw = Y.copy()
    t, ys = 0.978, 1 / (0.20912j)
    i, j = 3, 6
    Yw[i, i] += ys - ys / t**2
    Yw[j, j] += ys / t**2 - ys
    Sw = V * np.conj(Yw @ V)
    assert np.max(np.abs(Sw.imag - Snet.imag)) > 5e-2


def _random_alpha_voltages(k, rng):
    return rng.uniform(0.9, 1.1, k) * np.exp(1j * rng.uniform(-0.5, 0.5, k))


def test_kron_matches_full_network_solve(case1):
    rng = np.random.default_rng(0)
    full = build_ybus(case1)
    Yn = kron_reduce(full)
    Y = full.Y.toarray()
    a, b = full.alpha, full.beta
    for _ in range(3):
        ua = _random_alpha_voltages(a.size, rng)
        # full system with zero injection at the beta buses
        ub = np.linalg.solve(Y[np.ix_(b, b)], -Y[np.ix_(b, a)] @ ua)
        u = np.zeros(14, complex)
        u[a], u[b] = ua, ub
        i_full = Y @ u
        assert np.allclose(i_full[b], 0, atol=1e-12)
        assert np.allclose(Yn @ ua, i_full[a], atol=1e-10)


def _solve_full_network(full, iL, uM, ug):
    """The whole network by dense linear algebra: current injections i_L at the GFL buses,
    none at the other buses, voltages u_M at the GFM buses, u_g at the slack, zero at a
    bolted fault. Returns (u_L, i_M), the GFL voltages and the GFM currents it implies."""
    Y = full.Y.toarray()
    nb, n, m = Y.shape[0], full.n, full.m
    L, M, g = full.alpha[:n], full.alpha[n:n + m], full.alpha[n + m]
    known = np.zeros(nb, bool)
    known[M], known[g], known[full.grounded] = True, True, True
    u = np.zeros(nb, complex)
    u[M], u[g] = uM, ug
    i = np.zeros(nb, complex)
    i[L] = iL
    free = ~known                       # the GFL buses and every bus without a source
    u[free] = np.linalg.solve(Y[np.ix_(free, free)], i[free] - Y[np.ix_(free, known)] @ u[known])
    i_all = Y @ u
    assert np.allclose(i_all[free], i[free], atol=1e-10)
    return u[L], i_all[M]


@pytest.mark.parametrize("fault", [None, energyfn.BusFault(bus=4, z_f=0.05j),
                                   energyfn.BusFault(bus=4, z_f=0)])
def test_derived_matrices_eq11(case1, fault):
    """u_L = Z i_L - K_LM u_M - K_Lg u_g and i_M = K_ML i_L + Y_M~ u_M + Y_Mg~ u_g (eq. 10-11):
    the GFL inverters are current sources and the GFM inverters and the slack voltage
    sources, so the matrices must give the GFL voltages and GFM currents that the full
    Y-bus gives for random sources, solved as one dense system without any reduction."""
    rng = np.random.default_rng(1)
    rn = reduce(case1, fault)
    full = build_ybus(case1, fault)
    n, m = rn.n, rn.m
    assert n and m
    for _ in range(3):
        iL = rng.uniform(0.2, 1.0, n) * np.exp(1j * rng.uniform(-np.pi, np.pi, n))
        uM = _random_alpha_voltages(m, rng)
        ug = _random_alpha_voltages(1, rng)[0]
        uL, iM = _solve_full_network(full, iL, uM, ug)
        assert np.allclose(rn.Z @ iL - rn.K_LM @ uM - rn.K_Lg * ug, uL, atol=1e-10)
        assert np.allclose(rn.K_ML @ iL + rn.Y_Mt @ uM + rn.Y_Mgt * ug, iM, atol=1e-10)


def test_bolted_fault_is_limit_of_small_impedance(case1):
    bolted = reduce(case1, energyfn.BusFault(bus=4, z_f=0)).Y_new
    tiny = reduce(case1, energyfn.BusFault(bus=4, z_f=1e-9j)).Y_new
    pre = reduce(case1).Y_new
    assert np.allclose(bolted, tiny, atol=1e-6)
    assert not np.allclose(bolted, pre, atol=1e-2)


def test_line_outage_changes_network(case1):
    pre = reduce(case1).Y_new
    out = reduce(case1, energyfn.LineOutage(2, 3)).Y_new
    # branch 2-3 connects GFL1 (index 0) and GFM2 (index 3): the mutual admittance falls
    assert abs(out[0, 3]) < abs(pre[0, 3])
    with pytest.raises(energyfn.NetworkError):
        reduce(case1, energyfn.LineOutage(2, 14))


def test_bolted_fault_at_inverter_bus_is_refused(case1):
    with pytest.raises(energyfn.NetworkError, match="bus 2"):
        reduce(case1, energyfn.BusFault(bus=2, z_f=0))


def test_sag_does_not_change_network(case1):
    assert np.allclose(reduce(case1, energyfn.SlackVoltageSag(0.0)).Y_new, reduce(case1).Y_new)


def test_singular_YL_is_an_energyfn_error():
    Y = np.zeros((3, 3), complex)
    with pytest.raises(energyfn.NetworkError, match="singular"):
        derived_matrices(Y, 1, 1)
