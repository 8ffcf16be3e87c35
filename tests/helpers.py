"""Shared helpers for the tests: write ad-hoc case files on the bundled IEEE 14-bus network."""

from __future__ import annotations

from pathlib import Path

import pytest

MODELS = Path(__file__).resolve().parents[1] / "models"

try:                         # ANDES, an optional peer: its PSS/E grids and their reading
    import andes
    ANDES_CASES = Path(andes.__file__).parent / "cases"
except ImportError:
    andes = None
    ANDES_CASES = None
needs_andes = pytest.mark.skipif(andes is None, reason="ANDES is not installed")


def bare_case(net, slack_bus):
    """A case with no device: the network and an infinite bus, for Y-bus and power flow."""
    from energyfn.data.case import Base, Case, Slack

    return Case(name="t", description="", file=net.source, network=net,
                base=Base(S_base=net.base_mva), slack=Slack(bus=slack_bus), gfl=(), gfm=(),
                variants={}, faults={})


def write_case(tmp_path: Path, gfl_buses=(), gfm_buses=(), slack_bus=1, extra="",
               network=None, gfl_kw=None, gfm_kw=None) -> Path:
    """A TOML case with GFLs/GFMs on the given buses of case14 (or another network file)."""
    net = network or str(MODELS / "case14.m")
    gfl_kw = gfl_kw or {}
    gfm_kw = gfm_kw or {}
    lines = ["[case]", 'name = "adhoc"', f'network = "{net}"', "", "[slack]",
             f"bus = {slack_bus}", "U = 1.0", ""]
    for k, b in enumerate(gfl_buses):
        kw = dict(P=0.3 + 0.1 * k, Q=0.1, KP=0.2 + 0.05 * k, KI=20.0 + 5 * k)
        kw.update(gfl_kw)
        lines += ["[[gfl]]", f"bus = {b}"] + [f"{a} = {v}" for a, v in kw.items()] + [""]
    for k, b in enumerate(gfm_buses):
        kw = dict(P=0.4 + 0.1 * k, U=1.05, J=1.0 + 0.5 * k, D=3.0 + 0.5 * k)
        kw.update(gfm_kw)
        lines += ["[[gfm]]", f"bus = {b}"] + [f"{a} = {v}" for a, v in kw.items()] + [""]
    p = tmp_path / "adhoc.toml"
    p.write_text("\n".join(lines) + "\n" + extra)
    return p


SMIB_M = ("function mpc = smib\nmpc.version = '2';\nmpc.baseMVA = 100;\n"
          "mpc.bus = [\n1 3 0 0 0 0 1 1 0 0 1 1.1 0.9;\n2 1 0 0 0 0 1 1 0 0 1 1.1 0.9;\n];\n"
          "mpc.gen = [\n1 0 0 0 0 1 100 1 0 0 0 0 0 0 0 0 0 0 0 0 0;\n];\n"
          "mpc.branch = [\n1 2 0.01 0.2 0 0 0 0 0 0 1 -360 360;\n];\n")


def write_smib(tmp_path: Path, **gfm_kw) -> Path:
    """One GFM on bus 2 of a two-bus network (r + jx = 0.01 + j0.2), infinite bus at bus 1."""
    net = tmp_path / "smib.m"
    net.write_text(SMIB_M)
    return write_case(tmp_path, gfm_buses=(2,), network=str(net), gfm_kw=gfm_kw)


def attack_certificate(model, sep, cert, *, starts: int = 50, seed: int = 0):
    """An auditor's attack on a proved ellipsoid: multistart L-BFGS-B maximisations (exact
    CasADi gradients of the model's own f, not of the certificate's term bound) of
    h(y) / y'Py, h = 2 y'P f(x_s + y), over 0 < y'Py <= c. Returns (max ratio, y there)."""
    import casadi as ca
    import numpy as np
    from scipy.optimize import minimize

    nx = model.nx
    if cert.normal is None:
        W = np.linalg.inv(np.linalg.cholesky(cert.P).T)        # y = s W u/|u| has y'Py = s^2
    else:
        # no infinite bus: y on the hyperplane, y = T z, P = S'P_z S (S T = I)
        from energyfn.analysis.equilibria import coi_basis
        T, S = coi_basis(model, sep.p)
        W = T @ np.linalg.inv(np.linalg.cholesky(S @ cert.P @ S.T).T)
        assert np.max(np.abs(cert.normal @ T)) < 1e-12
    nu = W.shape[1]
    u, s = ca.MX.sym("u", nu), ca.MX.sym("s")
    y = s * ca.mtimes(ca.DM(W), u) / ca.norm_2(u)
    f = model.f(ca.DM(sep.x) + y, sep.p, sep.iref, sep.net)
    R = 2 * ca.dot(y, ca.mtimes(ca.DM(cert.P), f)) / s**2
    z = ca.vertcat(u, s)
    F = ca.Function("ratio", [z], [-R, -ca.gradient(R, z)])
    if model.N <= 12:
        F = F.expand()
    rc = float(np.sqrt(cert.c))
    rng = np.random.default_rng(seed)
    best, arg = -np.inf, None
    for k in range(starts):
        z0 = np.append(rng.normal(size=nu), rc * (1.0 if k % 2 == 0 else rng.uniform(0.05, 1)))

        def fun(zz):
            v, g = F(zz)
            return float(v), np.asarray(g).ravel()

        res = minimize(fun, z0, jac=True, method="L-BFGS-B",
                       bounds=[(None, None)] * nu + [(1e-3 * rc, rc)],
                       options={"maxiter": 300})
        if -res.fun > best:
            zz = res.x
            best = -float(res.fun)
            arg = zz[-1] * W @ zz[:-1] / np.linalg.norm(zz[:-1])
    return best, arg


def network_solution(case, x, iref, sources: dict):
    """Bus voltages and injections of the unreduced pre-fault network solved directly with
    numpy: GFL currents (iref = [I_d, I_q], in each PLL's frame) injected, the slack at U_g
    and each GFM either a voltage source (sources[k] = None) or a current source
    (sources[k] = its current). Returns (u, Y u, GFL buses, GFM buses)."""
    import numpy as np

    from energyfn.network.reduction import build_ybus

    full = build_ybus(case)
    Y = full.Y.toarray()
    n, m = len(case.gfl), len(case.gfm)
    dL, dM = x[:n], x[n:n + m]
    gfl, gfm, sl = full.alpha[:n], full.alpha[n:n + m], int(full.alpha[-1])
    vsrc = [int(gfm[k]) for k in range(m) if sources[k] is None] + [sl]
    vval = [case.gfm[k].U * np.exp(1j * dM[k]) for k in range(m) if sources[k] is None] + \
        [case.slack.U]
    inj = np.zeros(Y.shape[0], complex)
    inj[gfl] = (iref[:n] + 1j * iref[n:]) * np.exp(1j * dL)
    for k in range(m):
        if sources[k] is not None:
            inj[gfm[k]] = sources[k]
    free = np.array([b for b in range(Y.shape[0]) if b not in set(vsrc)])
    u = np.zeros(Y.shape[0], complex)
    u[vsrc] = vval
    u[free] = np.linalg.solve(Y[np.ix_(free, free)], inj[free] - Y[np.ix_(free, vsrc)] @ u[vsrc])
    return u, Y @ u, gfl, gfm


def attack_idle_bound(model, sep, cut, *, starts: int = 40, seed: int = 3) -> float:
    """Multistart L-BFGS-B maximisations of the largest mode margin above the release level
    (a limiter's current over its threshold, a GFL's v_th less its voltage, plus the
    release band) over the cut ellipsoid {y'(P/c)y <= 1}: the largest found (< 0: no
    limiter acts, and none latched on stays on, anywhere it tried)."""
    import numpy as np
    from scipy.optimize import minimize

    from energyfn.model.limits import RELEASE_BAND, reference_margin, scales

    band = RELEASE_BAND * scales(model, sep.p)

    L = np.linalg.cholesky(np.linalg.inv(cut.P / cut.c))
    rng = np.random.default_rng(seed)
    worst = -np.inf
    for _ in range(starts):
        def neg(z):
            y = L @ (z / max(1.0, np.linalg.norm(z)))
            return -np.max(reference_margin(model, sep.x + y, sep.p, sep.iref, sep.net)[0]
                           + band)
        z0 = rng.normal(size=model.nx)
        r = minimize(neg, z0 / np.linalg.norm(z0) * rng.uniform(0.5, 1), method="L-BFGS-B")
        worst = max(worst, -r.fun)
    return worst


def assert_non_binding(free, quiet, fault: str = "bus4_fault", t_clear: float = 0.05):
    """A model with limits that never engage (``quiet``) against the one without (``free``):
    the same trajectory to 1e-9 on the common samples, the same outcome, verdict, basis and
    V(t_c), no limiter interval. Returns quiet's trajectory."""
    import numpy as np
    import pytest

    import energyfn
    from energyfn.simulation.scenario import scenario
    from energyfn.simulation.simulate import Simulator

    runs = []
    for m in (free, quiet):
        sim = Simulator(m)
        runs.append((sim.run(scenario(m, fault), t_clear, 3.0, with_energy=False),
                     energyfn.assess(m, fault, t_clear, simulator=sim)))
    (t0, a0), (t1, a1) = runs
    common = np.isin(np.round(t1.t, 12), np.round(t0.t, 12))
    assert common.sum() == t0.t.size
    assert np.max(np.abs(t1.x[common] - t0.x)) < 1e-9
    assert t1.outcome == t0.outcome
    assert all(not spans for spans in t1.extra["limiter"]["active"].values())
    assert (a1.predicted, a1.basis) == (a0.predicted, a0.basis)
    assert a1.V_tc == pytest.approx(a0.V_tc, abs=1e-9)
    return t1


def assessed_from_scratch(case, fault, tc, exit_tol, energy=None, criterion=None):
    """assess's V_cr, V(t_c), energy CCT and mu (energy alone) from a new build of ``case``,
    the exit point bisected to ``exit_tol`` s, and V_cr's source: what a finite difference
    of the sensitivities compares with (the verdict's 0.1 ms moves a pebs V_cr by up to
    dV/dt * 1e-4, more than a small step's change)."""
    import energyfn
    from energyfn.analysis.energy import energy_function
    from energyfn.simulation.scenario import scenario
    from energyfn.simulation.simulate import Simulator
    from energyfn.verdict.analysis import analyse_fault

    m = energyfn.build_model(case)
    sim, sc = Simulator(m), scenario(m, fault)
    from energyfn.conventions import DEFAULT_CRITERION

    fa = analyse_fault(sim, sc, energy_function(m, sc.sep_post, kind=energy),
                       criterion or DEFAULT_CRITERION, t_max=max(2.0, 1.5 * tc),
                       exit_tol=exit_tol)
    a = energyfn.assess(m, fault, tc, confirm_mode="never", analysis=fa, simulator=sim)
    return {"V_cr": a.V_cr, "V_tc": a.V_tc, "t_exit": a.t_exit, "mu": a.mu}, a.source
