"""The proved ellipsoid (docs/method.md C11): the term decomposition it bounds equals the
CasADi model, its remainder bound holds pointwise, an auditor's multistart attack finds no
point with dW/dt >= 0, it is deterministic across processes, and its cache is keyed on
everything it depends on."""

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

import energyfn
from energyfn.analysis.certificate import (RemainderBound, local_certificate, nonlinear_terms,
                                           terms_f)
from energyfn.verdict.confirm import confirm
from energyfn.network.machines import case_toml
from energyfn.simulation.scenario import scenario
from energyfn.simulation.simulate import Simulator
from energyfn.verdict.status import (Basis, CertificateStatus, ConfirmationResult, Verdict,
                                     confirmation_verdict)
from helpers import MODELS, attack_certificate

BUNDLED = ["ieee14_mixed", "ieee9_mixed", "ieee39_inverters", "ieee39_mixed", "ieee118_mixed"]


@pytest.fixture(scope="module")
def alt39(tmp_path_factory):
    """IEEE 39 with 4 GFL + 5 GFM placed otherwise than ieee39_inverters (GFM and GFL
    swapped between the unit buses), no machines."""
    p = tmp_path_factory.mktemp("alt39") / "alt39.toml"
    p.write_text(case_toml(str(MODELS / "case39.m"), gfm=[30, 32, 33, 34, 39],
                           gfl=[35, 36, 37, 38], machines=False))
    return energyfn.build_model(energyfn.load_case(p))


_MODELS = {}


def _model(name, alt39):
    if name == "alt39":
        return alt39
    if name not in _MODELS:
        _MODELS[name] = energyfn.build_model(energyfn.load_case(name))
    return _MODELS[name]


@pytest.mark.parametrize("name", BUNDLED + ["alt39"])
def test_terms_rebuild_the_model(name, alt39):
    """f rebuilt from the Re/Im(C e^{j eta}) terms equals the CasADi phasor model far from
    the SEP (angles +-1 rad, frequencies 0.05 p.u.): the bound is about the model's f."""
    model = _model(name, alt39)
    sep = energyfn.find_sep(model)
    T = nonlinear_terms(model, sep.x, sep.p, sep.iref, sep.net)
    rng = np.random.default_rng(1)
    for _ in range(10):
        x = sep.x + np.concatenate([rng.uniform(-1, 1, model.N),
                                    rng.uniform(-0.05, 0.05, model.N)])
        ref = model.eval_f(x, sep.p, sep.iref, sep.net)
        assert np.max(np.abs(terms_f(model, x, T) - ref)) <= 1e-10 * (1 + np.max(np.abs(ref)))


@pytest.mark.parametrize("name", ["ieee14_mixed", "ieee39_mixed", "alt39"])
def test_remainder_bound_holds_pointwise(name, alt39):
    """|2 y'P g(y)| <= 2 s y'K(s)y with s = sqrt(y'Py), g = f(x_s + y) - f(x_s) - A y from
    the CasADi model and its Jacobian, at random points up to twice the proved level."""
    model = _model(name, alt39)
    sep = energyfn.find_sep(model)
    cert = local_certificate(model, sep)
    P = cert.P
    bound = RemainderBound(model, sep, P, np.linalg.inv(P))
    A = np.asarray(model.jac_x(sep.x, sep.p, sep.iref, sep.net))
    f0 = model.eval_f(sep.x, sep.p, sep.iref, sep.net)
    W = np.linalg.inv(np.linalg.cholesky(P).T)
    rng = np.random.default_rng(2)
    worst = -np.inf
    for _ in range(300):
        u = rng.normal(size=model.nx)
        s = np.sqrt(2 * cert.c) * rng.uniform(0.01, 1.0)
        y = s * W @ u / np.linalg.norm(u)
        g = model.eval_f(sep.x + y, sep.p, sep.iref, sep.net) - f0 - A @ y
        worst = max(worst, abs(2 * y @ P @ g) / (2 * s * y @ bound.K(s) @ y))
    assert worst <= 1.0


ATTACKED = [("ieee14_mixed", None), ("ieee14_mixed", "bus4_fault"), ("ieee9_mixed", None),
            ("ieee39_inverters", None), ("ieee39_mixed", "bus26_trip_26_29"),
            ("ieee118_mixed", None), ("alt39", None)]


@pytest.mark.parametrize("name,fault", ATTACKED)
def test_attack_finds_no_increase(name, fault, alt39):
    """50 multistart L-BFGS-B maximisations of h(y)/y'Py over 0 < y'Py <= c (exact
    gradients of the model's f): the maximum is negative on every post-fault SEP tried."""
    model = _model(name, alt39)
    sep = energyfn.find_sep(model)
    if fault is not None:
        sep = scenario(model, model.case.faults[fault], sep).sep_post
    cert = local_certificate(model, sep)
    assert cert.proved and cert.c > 0 and cert.eps < 1e-12 * cert.c
    worst, _ = attack_certificate(model, sep, cert, starts=50, seed=3)
    assert worst < 0


def test_certificate_is_deterministic_across_processes(model1, sep1):
    code = ("import energyfn, hashlib; from energyfn.analysis.certificate import local_certificate;"
            "m = energyfn.build_model(energyfn.load_case('ieee14_mixed').variant('case1'));"
            "c = local_certificate(m, energyfn.find_sep(m));"
            "print(c.c.hex(), hashlib.sha256(c.P.tobytes()).hexdigest())")
    outs = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True).stdout.strip() for _ in range(2)}
    assert len(outs) == 1
    c = local_certificate(model1, sep1)
    import hashlib
    assert outs.pop() == f"{c.c.hex()} {hashlib.sha256(c.P.tobytes()).hexdigest()}"


def test_certificate_cache_is_keyed_on_its_inputs(model1, sep1):
    c0 = local_certificate(model1, sep1)
    assert local_certificate(model1, sep1) is c0
    c1 = local_certificate(model1, sep1, ratios=(1e3,))
    assert c1 is not c0 and c1.info["q_ratio"] == 1e3
    # another GFL current reference: another SEP data, another certificate
    sep2 = replace(sep1, iref=sep1.iref * 1.01)
    assert local_certificate(model1, sep2) is not c0
    cache = model1.memo["local_certificates"]
    from energyfn.analysis.certificate import CACHE_SIZE
    for k in range(CACHE_SIZE + 5):
        local_certificate(model1, replace(sep1, p=sep1.p + 1e-9 * (k + 1)))
    assert len(cache) <= CACHE_SIZE


def test_unstable_equilibrium_gives_uncertified_not_an_error(model1, sep1):
    """A UEP (eigenvalue with positive real part) has no Lyapunov ellipsoid: status
    uncertified with the reason, and a confirmation with it decides nothing."""
    uep = energyfn.critical_energy(model1, sep1).uep.eq
    cert = local_certificate(model1, uep)
    assert cert.status is CertificateStatus.uncertified and not cert.proved and cert.c == 0
    assert "not exponentially stable" in cert.message           # the reason, in words
    sim = Simulator(model1)
    sc = scenario(model1, model1.case.faults["ug_sag"], sep1)
    conf = confirm(sim, sc, sc.sep_pre.x, cert)
    assert conf.result is ConfirmationResult.no_proved_region and conf.certified is None
    assert confirmation_verdict(conf) == (Verdict.uncertified, Basis.simulation_undecided)


def test_energy_plus_cross_term_is_no_lyapunov_function_of_a_lossy_machine_grid(tmp_path):
    """Why the proved region is a quadratic of the linearisation (C11), not a sublevel set
    of the transient energy function: on IEEE 39 with every generator but bus 31 a machine,
    P(eps) = Hess W + eps [[0, m], [m, 0]] (W plus the classic cross term eps (theta -
    theta_s)' m omega) has -(A'P + PA) indefinite for every eps tried: the transfer
    conductances' asymmetric coupling (3 % of the stiffness) enters dW/dt multiplied by
    omega_b and beats the damping. With the stiffness symmetrised (a lossless network) the
    same family decays at nearly 2 sigma, the best any quadratic can do (for an eigenvector
    v, v*Qv = 2 sigma_v v*Pv)."""
    from energyfn.analysis.energy import masses
    from energyfn.analysis.equilibria import find_sep

    p = tmp_path / "m39.toml"
    p.write_text(case_toml(str(MODELS / "case39.m"), gfm=[], gfl=[]))
    model = energyfn.build_model(energyfn.load_case(p))
    sep = find_sep(model)
    A = np.asarray(model.jac_x(sep.x, sep.p, sep.iref, sep.net))
    N, wb = model.N, model.omega_b
    m = masses(sep.p, model.n, model.m)
    Km = np.diag(m) @ A[N:, :N]                 # m * d(f_omega)/d(delta)
    sigma = -np.max(np.linalg.eigvals(A).real)

    def best_rate(A):
        S = -0.5 * (Km + Km.T)
        best = -np.inf
        for eps in np.logspace(-5, 0, 120):
            P = np.block([[S, eps * np.diag(m)], [eps * np.diag(m), wb * np.diag(m)]])
            if np.min(np.linalg.eigvalsh(P)) <= 0:
                continue
            Li = np.linalg.inv(np.linalg.cholesky(P))
            best = max(best, np.min(np.linalg.eigvalsh(Li @ -(A.T @ P + P @ A) @ Li.T)))
        return best

    assert np.linalg.norm(Km - Km.T) < 0.1 * np.linalg.norm(Km)      # a mildly lossy grid
    assert best_rate(A) < -0.1                  # indefinite for every eps: no proof from it
    A0 = A.copy()
    A0[N:, :N] = np.diag(1 / m) @ (0.5 * (Km + Km.T))
    sigma0 = -np.max(np.linalg.eigvals(A0).real)
    assert 0.9 * 2 * sigma0 < best_rate(A0) <= 2 * sigma0 + 1e-9
    assert sigma > 0


def test_decay_rate_is_proved_where_p_is_ill_conditioned():
    """mu with M - mu P > 0, by a Cholesky check: on a pencil with lambda(P) from 7e-3 to 2e5
    (as at ACTIVSg2000's post-fault SEPs) it is within a factor 2 of the pencil's smallest
    eigenvalue (scipy's generalized eigensolver) and below it, where taking the rounding
    bound off in the P metric (qc_error trace(P^-1)) left no rate at all."""
    from scipy.linalg import eigh

    from energyfn.analysis.certificate import proved_rate

    rng = np.random.default_rng(7)
    n = 200
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    P = Q @ np.diag(np.logspace(np.log10(7e-3), np.log10(2e5), n)) @ Q.T
    P = (P + P.T) / 2
    E = rng.standard_normal((n, n)) * 1e-3
    M = np.eye(n) + (E + E.T) / 2
    qe = 2e-7
    exact = eigh(M, P, eigvals_only=True)[0]
    Li = np.linalg.inv(np.linalg.cholesky(P))
    mu = proved_rate(M, P, Li, qe)
    assert exact / 2 < mu < exact
    assert np.linalg.eigvalsh(M - qe * np.eye(n) - mu * P)[0] > 0
    assert exact - qe * np.sum(Li * Li) < 0            # the old bound: nothing proved
    # an indefinite M proves no rate
    assert proved_rate(M - 2 * np.eye(n), P, Li, qe) == 0.0
