"""Energy analysis with no infinite bus (docs/method.md C23): the transient energy function
in centre-of-inertia coordinates, the UEP search, the exit point's reduced flow and the
proved ellipsoid on the invariant hyperplane sum(J delta_M) = 0. Checked against the
textbook centre-of-inertia TEF in closed form (a Kron reduction done here), against the
model's own f (finite differences, equilibria), by an auditor's multistart attack on the
certificate, and against simulation (no false stable verdict)."""

from __future__ import annotations

import numpy as np
import pytest

import energyfn
from energyfn.analysis.certificate import local_certificate, nonlinear_terms, terms_f
from energyfn.analysis.critical import critical_energy
from energyfn.analysis.energy import angle_plane_basis, energy_function
from energyfn.network.machines import case_toml
from energyfn.network.reduction import build_ybus, post_fault_fault
from energyfn.simulation.options import STABLE_OUTCOMES
from energyfn.simulation.scenario import resolve_fault, scenario
from energyfn.verdict.status import CertificateStatus
from helpers import MODELS, attack_certificate


@pytest.fixture(scope="module")
def m39(tmp_path_factory):
    """IEEE 39, every generator (bus 31 included) a classical machine: no infinite bus."""
    p = tmp_path_factory.mktemp("c39m") / "c39m.toml"
    p.write_text(case_toml(str(MODELS / "case39.m"), slack_kind="machine"))
    return energyfn.build_model(energyfn.load_case(p))


@pytest.fixture(scope="module")
def mix39(tmp_path_factory):
    """IEEE 39 with 3 GFL, 3 GFM and the other generators (the slack's too) machines."""
    p = tmp_path_factory.mktemp("c39x") / "c39x.toml"
    p.write_text(case_toml(str(MODELS / "case39.m"), gfm=[32, 35, 38], gfl=[33, 36, 37],
                           slack_kind="machine"))
    return energyfn.build_model(energyfn.load_case(p))


def _weights(model, p):
    J = p[4 * model.n + 2 * model.m:4 * model.n + 3 * model.m]
    c = np.zeros(model.N)
    c[model.n:] = J / J.sum()
    return c


def _on_plane(model, sep, rng, da, dw):
    """A random state on the hyperplane through the SEP (angles +-da, frequencies +-dw)."""
    c = _weights(model, sep.p)
    x = sep.x + np.concatenate([rng.uniform(-da, da, model.N), rng.uniform(-dw, dw, model.N)])
    x[:model.N] -= c @ x[:model.N]
    return x


@pytest.mark.parametrize("which", ["m39", "mix39"])
def test_zero_stationary_convex_on_the_plane_and_invariant(which, request):
    model = request.getfixturevalue(which)
    assert model.coi
    sep = energyfn.find_sep(model)
    E = energy_function(model, sep, kind="tef")
    assert abs(E.V(sep.x)) < 1e-12
    g = np.asarray(E.fns.grad_V(sep.x, *E.bound)).ravel()
    assert np.max(np.abs(g)) < 1e-9
    # the Hessian on the hyperplane is positive definite; the structural zero is the common
    # turn, removed by the restriction, not a soft mode of W
    T = angle_plane_basis(model, sep.p)
    H = E.hess_V_delta(sep.delta)
    assert np.linalg.eigvalsh(T.T @ H @ T)[0] > 0
    assert E.sep_min_curvature == pytest.approx(np.linalg.eigvalsh(T.T @ H @ T)[0], rel=1e-6)
    assert np.max(np.abs(H @ np.ones(model.N))) < 1e-8
    rng = np.random.default_rng(5)
    for _ in range(4):
        x = _on_plane(model, sep, rng, 0.5, 0.01)
        d = E.Vdot(x)
        f = model.eval_f(x, sep.p, sep.iref, sep.net)
        h = 1e-6
        fd = (E.V(x + h * f) - E.V(x - h * f)) / (2 * h)
        assert d["exact"] == pytest.approx(fd, rel=1e-5, abs=1e-7)
        assert d["exact"] == pytest.approx(d["damping"] + d["path"], abs=1e-9)
        # a common turn of the angles and a common frequency offset change nothing
        y = x.copy()
        y[:model.N] += 0.4
        y[model.N:] += 0.02
        assert E.V(y) == pytest.approx(E.V(x), abs=1e-10)


def test_paper_v_is_refused_without_an_infinite_bus(m39):
    sep = energyfn.find_sep(m39)
    with pytest.raises(energyfn.ParameterError, match="infinite bus"):
        energy_function(m39, sep, kind="paper")


def _kron(case, fault=None):
    full = build_ybus(case, fault)
    Y = full.Y.toarray()
    keep = np.asarray(full.alpha)[:len(case.gfm)]       # machine internal nodes (no slack)
    rest = np.array([k for k in range(Y.shape[0]) if k not in set(keep.tolist())])
    return Y[np.ix_(keep, keep)] - Y[np.ix_(keep, rest)] @ np.linalg.solve(
        Y[np.ix_(rest, rest)], Y[np.ix_(rest, keep)])


def test_machines_only_equals_the_textbook_coi_tef(m39):
    """Athay-Podmore-Virmani / Pai in centre-of-inertia coordinates (theta = delta - delta_COI,
    w~ = w - w_COI), ray approximation in closed form, on the hyperplane:
    W = sum M w~^2/2 - sum (P_i - E_i^2 G_ii - D_i w_s)(theta_i - theta_i^s)
        - sum_{i<j} C_ij (cos theta_ij - cos theta_ij^s)
        + sum_{i<j} D_ij (Dsum/Ddiff)(sin theta_ij - sin theta_ij^s);
    the centre-of-inertia acceleration term P_COI M_i/M_T drops out exactly there
    (sum M_i (theta_i - theta_i^s) = 0). Built from a Kron reduction done here, on the
    post-fault network of a fault-and-trip (w_s != 0)."""
    c, model = m39.case, m39
    assert model.n == 0 and model.m == 10
    fault = resolve_fault(model, "fault16_trip16-17")
    sc = scenario(model, fault)
    sep = sc.sep_post
    ws = sep.x[model.N]
    assert abs(ws) > 1e-6                    # the trip changes the losses: off nominal
    E = energy_function(model, sep, kind="tef")
    Yr = _kron(c, post_fault_fault(fault))
    G, B = Yr.real, Yr.imag
    Em = np.array([g.U for g in c.gfm])
    Pm = np.array([g.P for g in c.gfm])
    J = np.array([g.J for g in c.gfm])
    D = np.array([g.D for g in c.gfm])
    ob, k, ds = model.omega_b, model.m, sep.delta
    rng = np.random.default_rng(11)
    for _ in range(6):
        x = _on_plane(model, sep, rng, 1.0, 0.01)
        d, w = x[:k], x[k:]
        wt = w - J @ w / J.sum()
        W = np.sum(ob * J / 2 * wt ** 2) - np.sum((Pm - Em ** 2 * np.diag(G) - D * ws) * (d - ds))
        for i in range(k):
            for j in range(i + 1, k):
                dij, dsij = d[i] - d[j], ds[i] - ds[j]
                C, Dij = Em[i] * Em[j] * B[i, j], Em[i] * Em[j] * G[i, j]
                W -= C * (np.cos(dij) - np.cos(dsij))
                W += Dij * ((d[i] + d[j] - ds[i] - ds[j]) / (dij - dsij)) * (np.sin(dij) - np.sin(dsij))
        assert E.V(x) == pytest.approx(W, abs=1e-8 * (1 + abs(W)))


def test_ueps_are_equilibria_of_the_model_on_the_plane(m39):
    """Every equilibrium the search returns solves f = 0 at its own frame frequency (the
    model's f, not the search's residual), lies on the hyperplane, and is distinct modulo
    2 pi of each angle less the reference's; the closest UEP is type 1 with V = W there."""
    sep = energyfn.find_sep(m39)
    ce = critical_energy(m39, sep, "uep", energy=energy_function(m39, sep, kind="tef"))
    eqs = ce.equilibria
    assert len(eqs) > 5 and ce.uep is not None and ce.uep.type == 1
    c = _weights(m39, sep.p)
    keys = []
    for q in eqs:
        x = q.eq.x
        assert abs(c @ x[:m39.N]) < 1e-10
        assert np.ptp(x[m39.N:]) == 0.0                     # one common frequency
        f = m39.eval_f(x, sep.p, sep.iref, sep.net)
        assert np.max(np.abs(f)) < 1e-8
        k = np.angle(np.exp(1j * (x[:m39.N] - x[m39.N - 1])))
        assert all(np.max(np.abs(np.angle(np.exp(1j * (k - o))))) > 1e-6 for o in keys)
        keys.append(k)
    E = energy_function(m39, sep, kind="tef")
    assert ce.V_uep == pytest.approx(E.V(ce.uep.eq.x), abs=1e-10)


def test_reduced_flow_keeps_the_plane_and_has_the_equilibria(m39):
    """The exit point's reduced angle flow (C23) keeps sum(J delta_M) fixed and returns to
    the SEP from near it; its zeros are the model's equilibria (the closest UEP)."""
    from energyfn.verdict.exitpoint import _flow, _returns

    sep = energyfn.find_sep(m39)
    c = _weights(m39, sep.p)
    rng = np.random.default_rng(2)
    d0 = sep.delta + rng.uniform(-0.2, 0.2, m39.N)
    d0 -= c @ d0
    D, rn = _flow(m39, sep, d0, 1.0)
    assert np.max(np.abs(c @ D)) < 1e-9
    assert _returns(m39, sep, d0)
    uep = critical_energy(m39, sep, "uep").uep.eq
    D, rn = _flow(m39, sep, uep.delta, 0.1)
    assert np.max(np.abs(D[:, -1] - uep.delta)) < 1e-8 and rn[-1] < 1e-8


@pytest.mark.parametrize("which,fault", [("m39", None), ("m39", "fault16_trip16-17"),
                                         ("mix39", None), ("mix39", "fault16_trip16-17")])
def test_certificate_on_the_plane_survives_the_attack(which, fault, request):
    """The ellipsoid is proved on the hyperplane (the structural zero removed, not a failed
    Lyapunov solve), and 50 multistart maximisations of h(y)/y'Py over it, y on the
    hyperplane, exact gradients of the model's f, find no increase."""
    model = request.getfixturevalue(which)
    sep = energyfn.find_sep(model)
    if fault is not None:
        sep = scenario(model, fault, sep).sep_post
    cert = local_certificate(model, sep)
    assert cert.proved and cert.c > 0 and cert.eps < 1e-12 * cert.c
    assert cert.info["sigma"] > 0 and cert.normal is not None
    worst, _ = attack_certificate(model, sep, cert, starts=50, seed=4)
    assert worst < 0
    # a point off the hyperplane is not inside, whatever its P-level
    x = sep.x.copy()
    x[:model.N] += 1e-6
    assert not cert.contains(x[None, :])[0]
    T = nonlinear_terms(model, sep.x, sep.p, sep.iref, sep.net)
    y = sep.x + np.concatenate([np.full(model.N, 0.1), np.full(model.N, 0.01)])
    ref = model.eval_f(y, sep.p, sep.iref, sep.net)
    assert np.max(np.abs(terms_f(model, y, T) - ref)) < 1e-10 * (1 + np.max(np.abs(ref)))


@pytest.mark.parametrize("which,fault", [("m39", "bus16"), ("m39", "fault16_trip16-17"),
                                         ("mix39", "bus29")])
def test_default_verdict_is_never_stable_where_simulation_slips(which, fault, request):
    """The default verdict (tef, pebs, confirmed) against simulation around the simulated
    CCT and up to 4x it: never stable where the run slips; the energy CCT is finite and
    within 15 % of the simulated one."""
    model = request.getfixturevalue(which)
    r = energyfn.critical_clearing_time(model, fault, method="both")
    cs = r.cct_simulation
    assert r.cct_energy is not None and abs(r.cct_energy / cs - 1) < 0.15
    assert r.cct_confirmed <= cs + 1e-3
    stable = {o.value for o in STABLE_OUTCOMES}
    sims = []
    for k in (0.9, 1.02, 1.1, 2.0, 4.0):
        a = energyfn.assess(model, fault, k * cs, simulate=True, t_end=10.0)
        sims.append(a.simulated)
        if a.predicted == "stable":
            assert a.simulated in stable, (fault, k, a.simulated)
    assert sims[0] in stable and sims[-1] == "pole_slip"      # both sides were tried


def test_reach_on_the_plane_and_a_limited_gfm(mix39):
    """The region's reach R (max (e'y)^2 = c e'Re) on the hyperplane, where P is singular:
    the maximiser R e / sqrt(e'Re) lies on the hyperplane, on the boundary, and attains it;
    and with a current-limited GFM the idle cut (C20) works from R, not from inv(P)."""
    sep = energyfn.find_sep(mix39)
    cert = local_certificate(mix39, sep)
    R = cert.reach()
    rng = np.random.default_rng(8)
    for _ in range(5):
        e = rng.normal(size=mix39.nx)
        y = R @ e / np.sqrt(e @ R @ e)
        assert abs(cert.normal @ y) < 1e-12
        assert y @ cert.P @ y == pytest.approx(1.0, rel=1e-9)
        assert e @ y == pytest.approx(np.sqrt(e @ R @ e), rel=1e-9)
    out = mix39.outputs(sep.x, sep.p, sep.iref, sep.net)
    rated = np.hypot(np.asarray(out[4]).ravel(), np.asarray(out[5]).ravel()) / 0.9
    k = next(i for i, g in enumerate(mix39.case.gfm) if g.kind == "inverter")
    lim = energyfn.build_model(mix39.case.with_params({f"gfm{k + 1}.i_max": float(1.5 * rated[k])}))
    assert lim.coi and lim.switching
    sl = energyfn.find_sep(lim)
    from energyfn.analysis.certificate import idle_certificate

    c_lim = idle_certificate(lim, sl, local_certificate(lim, sl))
    assert c_lim.proved and 0 < c_lim.c <= local_certificate(lim, sl).c


def test_undamped_machine_slack_has_w_but_no_ellipsoid(m39):
    """D = 0 everywhere (PSS/E data): a relative equilibrium (C19), marginal. W is still zero
    and stationary there (the common acceleration removed by Pi), but no ellipsoid is
    claimed, whatever sign the round-off of its zero real parts has (C17, C23)."""
    model = energyfn.build_model(m39.case.with_params({"sg.D": 0.0}))
    sep = energyfn.find_sep(model, require_stable=False)
    assert sep.marginal
    E = energy_function(model, sep, kind="tef")
    g = np.asarray(E.fns.grad_V(sep.x, *E.bound)).ravel()
    assert abs(E.V(sep.x)) < 1e-12 and np.max(np.abs(g)) < 1e-9
    cert = local_certificate(model, sep)
    assert cert.status is CertificateStatus.uncertified and not cert.proved
    assert "not exponentially stable" in cert.message           # the reason, in words


def test_copy_of_a_reference_against_the_rest_equilibrium_keeps_the_group(m39):
    """A 2 pi copy is chosen on the angles relative to the reference (largest J); when the
    rest turns together against it by about pi, the copy keeps the group together (C8),
    rather than splitting it into +pi and -pi parts because the reference's own zero
    diluted the coherence test (found by review: W 34.2 against 26.8 for one UEP)."""
    from energyfn.analysis.equilibria import _reference, canonical_copy

    sep = energyfn.find_sep(m39)
    k = _reference(m39)
    rest = np.arange(m39.N) != k
    rng = np.random.default_rng(0)
    d = sep.delta.copy()
    d[rest] += 3.0 + rng.uniform(-0.3, 0.3, rest.sum())      # some past pi, some not
    out = canonical_copy(m39, d, sep)
    rel = (out - out[k]) - (sep.delta - sep.delta[k])
    assert np.ptp(rel[rest]) < 1.0                            # one group, not split
    assert abs(_weights(m39, sep.p) @ out) < 1e-12            # on the hyperplane
    # and it is a 2 pi copy of d, up to a common turn
    diff = (out - out[k]) - (d - d[k])
    assert np.max(np.abs(diff / (2 * np.pi) - np.round(diff / (2 * np.pi)))) < 1e-9


def test_level_of_a_point_just_off_the_plane_is_its_projection(m39):
    """f sees angle differences only, so a point off H by a common turn e moves as its
    projection x - e 1 does: the level is the projection's (not the stored coordinates')."""
    sep = energyfn.find_sep(m39)
    cert = local_certificate(m39, sep)
    rng = np.random.default_rng(9)
    x = _on_plane(m39, sep, rng, 0.01, 1e-4)
    y = x.copy()
    y[:m39.N] += 5e-10                                          # a common turn, off H
    assert cert.level(y[None, :])[0] == pytest.approx(cert.level(x[None, :])[0], rel=1e-9)
