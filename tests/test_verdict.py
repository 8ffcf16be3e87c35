"""The verdict: first exit vs an independent scipy trajectory, the SMIB equal-area CCT, the
controlling UEP, the certified ellipsoid checked by independent sampling, the confirmation
against long simulations, long faults, uncertified criteria, and the reference's slip rule."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

import energyfn
from energyfn.analysis.energy import energy_function
from energyfn.simulation.classify import classify
from energyfn.simulation.options import Outcome, SimOptions
from energyfn.simulation.scenario import scenario
from energyfn.simulation.simulate import Simulator
from energyfn.workflows.validate import validate
from energyfn.verdict.analysis import analyse_fault, confirm, first_exit, local_certificate
from energyfn.verdict.status import ExitReason
from helpers import write_smib


@pytest.fixture(scope="module")
def sag(model1):
    sim = Simulator(model1)
    sc = scenario(model1, model1.case.faults["ug_sag"])
    return sim, sc, energy_function(model1, sc.sep_post, kind="paper")


def test_first_exit_equals_independent_crossing(model1, sag):
    """t_exit with the Hermite root equals the V = V_cr crossing of a scipy (Radau)
    fault-on trajectory, V evaluated point by point."""
    sim, sc, E = sag
    fa = analyse_fault(sim, sc, E, "uep")
    assert fa.exit.reason is ExitReason.V_cr
    p, iref, net = sc.p_fault, sc.sep_pre.iref, sc.net_fault
    sol = solve_ivp(lambda t, x: model1.eval_f(x, p, iref, net), (0, 0.12), sc.sep_pre.x,
                    method="Radau", rtol=1e-11, atol=1e-12, dense_output=True)
    t_ref = brentq(lambda t: E.V(sol.sol(t)) - fa.V_cr, 0.01, 0.12, xtol=1e-12)
    assert fa.cct_energy == pytest.approx(t_ref, abs=2e-6)
    # V rises monotonically on [0, t_exit] here, so max V on [0, t_c] is V(t_c) before it
    a = energyfn.assess(model1, "ug_sag", 0.06, criterion="uep", analysis=fa, energy="paper")
    assert a.V_max == pytest.approx(a.V_tc, rel=1e-9)


def test_long_fault_is_unstable_although_V_tc_is_low(model1):
    """Bundled case, sag cleared at 0.28 s: V(t_c) < 0 after the slip (mu > 0 by eq. 41),
    yet the trajectory left the estimate long before: not proved stable (the energy alone
    never says unstable), and the simulation slips."""
    for crit in ("cuep", "pebs", "uep", "min"):
        a = energyfn.assess(model1, "ug_sag", 0.28, simulate=True, criterion=crit, energy="paper")
        # what the old verdict used: mu of eq. (41) from V(t_c) alone says "very secure"
        assert a.V_tc < 0 and energyfn.stability_index(a.V_tc, a.V_cr) > 1
        assert a.mu is None and any("not a margin" in m for m in a.messages)
        assert a.V_max > a.V_cr and a.t_exit < 0.1
        assert a.predicted == "not_proved_stable" and a.simulated == "pole_slip"
        assert a.basis_code == "energy"


def test_validate_wide_range_has_no_false_stable(model1):
    v = validate(model1, ["ug_sag", "bus4_fault"], np.arange(0.02, 0.301, 0.02), with_cct=False, energy="paper")
    for f, per in v.counts.items():
        for c, cnt in per.items():
            assert cnt["false_stable"] == 0, (f, c, cnt)
            assert sum(cnt.values()) == 15


def test_smib_first_exit_equals_equal_area_cct(tmp_path):
    """Single undamped GFM on the infinite bus (V is the exact swing energy): the controlling
    UEP is the closed-form UEP 2 phi - delta_s and the first-exit CCT equals the equal-area
    CCT computed independently from the energy balance."""
    case = energyfn.load_case(write_smib(tmp_path, D=0.0, P=0.8))
    model = energyfn.build_model(case)
    sep = energyfn.find_sep(model, require_stable=False)
    rn = model.network
    G, Gg, Bg = rn.Y_Mt[0, 0].real, rn.Y_Mgt[0].real, rn.Y_Mgt[0].imag
    g = case.gfm[0]
    U, P, J, ob = g.U, g.P, g.J, model.omega_b
    ds = sep.delta[0]
    du = 2 * np.arctan2(Bg, Gg) - ds
    du = ds + (du - ds + np.pi) % (2 * np.pi) - np.pi

    def W(d, w):
        return ob * J * w**2 / 2 + (G * U**2 - P) * (d - ds) + U * (
            Gg * (np.sin(d) - np.sin(ds)) - Bg * (np.cos(d) - np.cos(ds)))

    a = (P - G * U**2) / J
    def gap(t):
        return W(ds + ob * a * t**2 / 2, a * t) - W(du, 0.0)

    ts = np.linspace(1e-6, 1.0, 20001)
    k = int(np.argmax(gap(ts) > 0))                  # first crossing of the energy balance
    t_eac = brentq(gap, ts[k - 1], ts[k])
    sim = Simulator(model)
    sc = scenario(model, energyfn.SlackVoltageSag(0.0), sep)
    fa = analyse_fault(sim, sc, energy_function(model, sep, kind="paper"), "cuep")
    assert fa.source == "cuep" and fa.cuep.eq.delta[0] == pytest.approx(du, abs=1e-9)
    assert fa.V_cr == pytest.approx(W(du, 0.0), rel=1e-9)
    assert fa.cct_energy == pytest.approx(t_eac, abs=1e-5)
    # in one dimension the exit point is the UEP itself: pebs gives the same CCT
    fp = analyse_fault(sim, sc, energy_function(model, sep, kind="paper"), "pebs")
    assert fp.source == "pebs" and fp.V_cr == pytest.approx(W(du, 0.0), rel=1e-3)
    assert fp.cct_energy == pytest.approx(t_eac, abs=1e-4)


def test_controlling_uep_is_an_equilibrium_on_the_exit_side(model1, sag):
    sim, sc, E = sag
    fa = analyse_fault(sim, sc, E, "cuep")
    eq = fa.cuep.eq
    assert eq.type == 1 and eq.residual < 1e-9
    # the independent residual of the model at the CUEP is zero
    assert np.max(np.abs(model1.eval_f(eq.x, eq.p, eq.iref, eq.net))) < 1e-8
    # it is the GFM2 flip (up to a 2 pi copy of a GFL angle), as the closest UEP
    uep = energyfn.critical_energy(model1, sc.sep_post, energy=energy_function(model1, sc.sep_post, kind="paper")).uep
    assert abs(eq.delta[3] - uep.delta[3]) < 1e-6
    assert fa.V_cr == pytest.approx(E.V(eq.x))


def test_confirmation_agrees_with_long_simulation(model1, sag):
    sim, sc, E = sag
    cert = local_certificate(model1, sc.sep_post)
    fa = analyse_fault(sim, sc, E, "uep")
    for tc, expect in ((0.05, True), (0.08, True), (0.095, False)):
        c = confirm(sim, sc, fa.fault_on.state_at(sim, sc, tc), cert, t_clear=tc)
        ref = sim.run(sc, tc, 30.0, with_energy=False).outcome
        assert c.certified is expect
        assert (ref == Outcome.returned_to_sep) is expect


def test_uncertified_criterion_does_not_abort_validate():
    """IEEE 39-bus with 9 inverters: the dOmega candidate is negative, so `min` is
    uncertified; validate still counts every point and the default verdict has none false."""
    model = energyfn.build_model(energyfn.load_case("ieee39_inverters"))
    v = validate(model, ["bus16_fault"], [0.01, 0.02, 0.03, 0.04, 0.06], with_cct=False, energy="paper")
    per = v.counts["bus16_fault"]
    assert per["min"]["uncertified"] == 5 and v.V_cr["bus16_fault"]["min"] is None
    assert any("uncertified" in m for m in v.messages["bus16_fault"]["min"])
    from energyfn.workflows.validate import DEFAULT_VERDICT

    for c in ("cuep", DEFAULT_VERDICT):
        assert per[c]["false_stable"] == 0 and per[c]["uncertified"] == 0
    r = energyfn.critical_clearing_time(model, "bus16_fault", "energy", criterion="min", energy="paper")
    assert r.cct_energy is None and not r.certified and r.messages


def test_slip_rule_keeps_a_swing_past_pi_that_returns():
    """A swing to 3.16 rad that decays back to the SEP is not a pole slip (slip angle 2 pi);
    a run that keeps turning is."""
    class M:
        N = 1

    class S:
        delta = np.array([0.0])
        x = np.array([0.0, 0.0])    # (angle, frequency) of the SEP
        marginal = False            # a damped SEP

    t = np.linspace(0, 30, 3001)
    d = 3.16 * np.exp(-0.3 * t) * np.cos(5 * t)
    w = np.gradient(d, t) / (120 * np.pi)
    X = np.column_stack([d, w])
    o = SimOptions()
    assert classify(M, S, t, X, "success", False, o) == Outcome.returned_to_sep
    X2 = np.column_stack([0.5 * t, np.full_like(t, 0.5 / (120 * np.pi))])
    assert classify(M, S, t, X2, "success", False, o) == Outcome.pole_slip


def test_fault_and_trip_post_fault_sep_satisfies_the_tripped_network(model1):
    """Fault at bus 4 cleared by tripping 4-5: at the post-fault SEP, direct phasor arithmetic
    on the unreduced tripped network gives P_M = P_ref at the GFMs and u_q = 0 at the GFLs."""
    from energyfn.network.reduction import build_ybus

    f = energyfn.BusFault(4, trip=(4, 5))
    sc = scenario(model1, f)
    sp = sc.sep_post
    assert np.max(np.abs(sp.delta - sc.sep_pre.delta)) > 1e-4     # the SEP moved
    full = build_ybus(model1.case, energyfn.LineOutage(4, 5))
    Y = full.Y.toarray()
    n, m = model1.n, model1.m
    a, b = full.alpha, full.beta
    u = np.zeros(Y.shape[0], complex)
    U = sp.p[4 * n + m:4 * n + 2 * m]
    u[a[n:n + m]] = U * np.exp(1j * sp.delta[n:])
    u[a[-1]] = sp.p[-1]
    iL = (sp.iref[:n] + 1j * sp.iref[n:]) * np.exp(1j * sp.delta[:n])
    # unknown voltages: GFL buses and the eliminated buses; injections iL and 0
    free = np.concatenate([a[:n], b])
    known = np.concatenate([a[n:n + m], [a[-1]]])
    inj = np.concatenate([iL, np.zeros(b.size)])
    u[free] = np.linalg.solve(Y[np.ix_(free, free)], inj - Y[np.ix_(free, known)] @ u[known])
    i = Y @ u
    P_M = (u[a[n:n + m]] * np.conj(i[a[n:n + m]])).real
    uq = (u[a[:n]] * np.exp(-1j * sp.delta[:n])).imag
    assert np.allclose(P_M, sp.p[4 * n:4 * n + m], atol=1e-9)
    assert np.allclose(uq, 0, atol=1e-9)
    sim = Simulator(model1)
    tr = sim.run(sc, 0.05, 10.0, with_energy=False)
    assert tr.outcome == Outcome.returned_to_sep
    assert np.allclose(tr.x[-1, :n + m], sp.delta, atol=1e-3)


@pytest.fixture(scope="module")
def inv39():
    model = energyfn.build_model(energyfn.load_case("ieee39_inverters"))
    return model, Simulator(model)


@pytest.fixture(scope="module")
def mixed39():
    model = energyfn.build_model(energyfn.load_case("ieee39_mixed"))
    return model, Simulator(model)


@pytest.mark.parametrize("grid,fault", [("inv39", "fault21_trip16-21"),
                                        ("mixed39", "fault1_trip1-39"),
                                        ("mixed39", "fault9_trip8-9")])
def test_pebs_trajectory_cut_after_the_basin_gives_the_whole_trajectorys_verdict(
        request, grid, fault):
    """The pebs verdict stops the fault-on integration one chunk after the trajectory has
    left the reduced flow's basin (C14). Recomputed here the long way, on the whole 2 s
    trajectory with a fresh basin test: the same exit point, V_cr and first exit, on a
    trajectory that really was cut."""
    from energyfn.verdict.analysis import controlling_uep, fault_on, first_exit

    model, sim = request.getfixturevalue(grid)
    sc = scenario(model, fault)
    E = energy_function(model, sc.sep_post, kind="tef")
    fa = analyse_fault(sim, sc, E, "pebs")
    fo = fault_on(sim, sc, E, 2.0)
    cu = controlling_uep(sim, sc, E, fo)
    assert fa.source == "pebs" and cu.V_exit > 0
    assert fa.fault_on.t[-1] < fo.t[-1] - 0.05          # cut
    assert fa.cuep.t_exit_point == cu.t_exit_point
    assert fa.V_cr == cu.V_exit
    ex = first_exit(fo, cu.V_exit, at_state=True)        # pebs: Omega at the state
    assert ex.t is not None and fa.exit.t == pytest.approx(ex.t, abs=1e-12)
    assert fa.exit.reason == ex.reason


def test_dV_at_equals_a_difference_of_V_along_the_fault_on_samples(inv39):
    """dV/dt is computed only where the Hermite root needs it: at every tenth sample it
    equals a central difference of the stored V (1 ms samples, O(h^2))."""
    from energyfn.verdict.analysis import fault_on

    model, sim = inv39
    sc = scenario(model, "fault15_trip15-16")
    E = energy_function(model, sc.sep_post, kind="tef")
    fo = fault_on(sim, sc, E, 0.1)
    for k in range(5, fo.t.size - 1, 10):
        fd = (fo.V[k + 1] - fo.V[k - 1]) / (fo.t[k + 1] - fo.t[k - 1])
        assert fo.dV_at(k) == pytest.approx(fd, rel=2e-3, abs=1e-3)


def test_V_max_covers_clearing_after_the_stored_trajectory(inv39):
    """t_c past the end of the (cut) pebs trajectory, after its first exit: the verdict is
    decided at the exit, so the fault-on trajectory is not integrated on to t_c (issue 37:
    t_c = 1e6 s ran for hours); V(t_c) and max V are taken at its end, t_capped, and equal
    an independent 1 ms trajectory's there. Before the exit (t_c within the trajectory) they
    are those at t_c."""
    from energyfn.verdict.analysis import fault_on

    model, sim = inv39
    f = "fault5_trip5-6"
    sc = scenario(model, f)
    E = energy_function(model, sc.sep_post, kind="tef")
    fa = analyse_fault(sim, sc, E, "pebs")
    t_end = float(fa.fault_on.t[-1])
    assert fa.exit.t is not None and fa.exit.t <= t_end
    a = energyfn.assess(model, f, t_end + 0.25, analysis=fa, simulator=sim,
                        confirm_mode="never")
    assert a.t_capped == t_end and a.predicted == "not_proved_stable"
    assert any("capped" in m for m in a.messages)
    ref = fault_on(sim, sc, E, t_end, stop_slip=np.inf, stop_V=np.inf)
    assert ref.t[-1] == pytest.approx(t_end)
    assert a.V_max == pytest.approx(float(np.max(ref.V)), rel=1e-5)
    assert a.V_tc == pytest.approx(float(ref.V[-1]), rel=1e-5)
    b = energyfn.assess(model, f, 0.5 * fa.exit.t, analysis=fa, simulator=sim,
                        confirm_mode="never")
    assert b.t_capped is None


def test_pebs_without_the_cuep_search_gives_the_same_verdict(inv39):
    """The screen skips the controlling UEP that pebs does not use: V_cr, the exit and the
    exit point are those of the full analysis, and no UEP is reported."""
    model, sim = inv39
    for fault in ("fault5_trip5-6", "fault15_trip15-16", "bus8"):
        sc = scenario(model, fault)
        E = energy_function(model, sc.sep_post, kind="tef")
        full = analyse_fault(sim, sc, E, "pebs")
        fast = analyse_fault(sim, sc, E, "pebs", search_cuep=False)
        assert full.cuep.eq is not None and fast.cuep.eq is None and fast.cuep.V is None
        assert (fast.V_cr, fast.source, fast.cct_energy, fast.exit.reason) == \
            (full.V_cr, full.source, full.cct_energy, full.exit.reason)
        assert fast.cuep.t_exit_point == full.cuep.t_exit_point


def test_a_proof_from_the_looser_confirming_run_holds_at_tight_tolerances(model1, monkeypatch):
    """The confirming run is made at CONFIRM_TOL (1e-6), looser than the verdict's 1e-8. A
    proved entry must hold on an independent run 10^4 times tighter (1e-12) through the
    fault: the state at the entry time lies inside the proved ellipsoid there too (level
    W / c < 1); every other outcome (a slip here) is the one the simulator's own tolerances
    give. The re-check behind each proof runs tighter than the simulator's own tolerances,
    not only than the looser run's: a spy reads the options of the Simulator it runs on
    (its integrators are built from them) and compares them with the simulator's."""
    import energyfn.verdict.confirm as confirmation
    from energyfn.tolerances import CONFIRM_TOL
    from energyfn.verdict.confirm import _confirm, confirm_simulator, default_horizon
    from energyfn.simulation.options import SimOptions

    sim = Simulator(model1)
    fast = confirm_simulator(sim)
    assert sim.opt.rtol < CONFIRM_TOL[0] and fast.opt.rtol == CONFIRM_TOL[0]
    rechecks, tight_rerun = [], confirmation._tight_rerun

    def spy(s, *a):
        out = tight_rerun(s, *a)
        rechecks.append((out["sim"].opt.rtol, out["sim"].opt.atol))
        return out
    monkeypatch.setattr(confirmation, "_tight_rerun", spy)
    ref = Simulator(model1, options=SimOptions(rtol=1e-12, atol=1e-14))
    seen = set()
    for name in ("bus4_fault", "bus7", "fault13_trip6-13"):
        sc = scenario(model1, name)
        cert = local_certificate(model1, sc.sep_post)
        for tc in (0.05, 0.1, 0.2):
            x = sim.segment(sc, "fault", sc.sep_pre.x, tc, 1)[1][-1]
            c = confirm(sim, sc, x, cert, t_clear=tc)
            seen.add(c.certified)
            if c.certified:
                xr = ref.segment(sc, "fault", sc.sep_pre.x, tc, 1)[1][-1]
                xr = ref.segment(sc, "post", xr, c.t, 1)[1][-1] if c.t > 0 else xr
                assert cert.level(xr[None, :])[0] < 0.999, (name, tc)     # W / c
            else:
                base = _confirm(sim, sc, x, cert, tc, default_horizon(sc), 0.25, 25)
                assert (c.result, c.t, c.message) == (base.result, base.t, base.message)
    assert seen == {True, False}        # both branches were exercised
    assert rechecks and all(r < sim.opt.rtol and a < sim.opt.atol for r, a in rechecks)


def test_no_exit_up_to_t_max_is_confirmed_there(case1):
    """A line trip whose fault-on trajectory stays inside the estimate for 2 s: the energy
    CCT is None (above t_max) and the confirmed CCT is t_max = 2 s, a proof at that clearing
    time; an independent 30 s simulation cleared at 2 s returns to the post-fault SEP, and
    the simulated CCT is above t_max too."""
    model = energyfn.build_model(case1)
    r = energyfn.critical_clearing_time(model, "fault9_trip4-9", "both")
    assert r.certified and r.cct_energy is None and r.exit_reason is ExitReason.none
    assert r.cct_confirmed == pytest.approx(2.0, abs=1e-9)
    assert r.cct_simulation is None
    assert any("the CCT is above it" in m for m in r.messages) and r.above_t_max
    assert r.to_dict()["cct_above_t_max"] is True
    sc = scenario(model, "fault9_trip4-9")
    out = Simulator(model).run(sc, 2.0, 30.0, with_energy=False).outcome
    assert out == Outcome.returned_to_sep


def test_tef_exit_from_omega_waits_for_energy_injection():
    """ieee39_inverters, fault at bus 2 cleared by tripping line 1-2: the fault-on angles
    leave Omega (lambda_min(M) <= 0) well before the simulated CCT. With the tef the exit
    there is the first sample outside Omega where the post-fault damping injects energy,
    omega_b sum_i omega_i m_i (f_omega_i(x) - f_omega_i(delta, 0)) > 0, computed here from
    the model's f alone; that exit is later than Omega's and still below the simulated CCT.
    The paper's V, and the tef with a fault-independent V_cr (uep, min), keep Omega's
    exit."""
    from energyfn.verdict.cct import cct_simulation
    from energyfn.analysis.energy import masses

    model = energyfn.build_model(energyfn.load_case("ieee39_inverters"))
    sim = Simulator(model)
    sc = scenario(model, "fault2_trip1-2")
    fa = analyse_fault(sim, sc, energy_function(model, sc.sep_post, kind="tef"), "pebs")
    fo, ex, N, sep = fa.fault_on, fa.exit, model.N, sc.sep_post
    k_omega = int(np.argmax(fo.lambda_min <= 0))
    assert fo.lambda_min[k_omega] <= 0 and ex.reason is ExitReason.omega and ex.injection
    m = masses(sep.p, model.n, model.m)

    def injection(x):
        a = model.eval_f(x, sep.p, sep.iref, sep.net)[N:]
        rest = np.concatenate([x[:N], np.zeros(N)])
        b = model.eval_f(rest, sep.p, sep.iref, sep.net)[N:]
        return model.omega_b * float(x[N:] @ (m * (a - b)))

    k = int(np.searchsorted(fo.t, ex.t)) + 1            # the first sample counted outside
    assert ex.t > fo.t[k_omega] + 5e-3
    assert fo.lambda_min[k] <= 0 and injection(fo.x[k]) > 0
    assert all(injection(fo.x[j]) <= 0 for j in range(k_omega, k))
    cct = cct_simulation(sim, sc)[0]
    assert ex.t <= cct
    E_p = energy_function(model, sc.sep_post, kind="paper")
    fa_p = analyse_fault(sim, sc, E_p, "pebs")
    assert fa_p.fault_on.injection is None           # the paper's V: Omega alone
    from dataclasses import replace

    from energyfn.verdict.faulton import AlongSamples

    ex0 = first_exit(replace(fo, energy=AlongSamples.known(fo.V, fo.lambda_min, None)),
                     np.inf, at_state=True)
    assert (ex0.reason, ex0.t, ex0.injection) == (ExitReason.omega, fo.t[k_omega - 1], False)
    # a fault-independent V_cr (uep, min) keeps Omega itself
    fa_u = analyse_fault(sim, sc, energy_function(model, sc.sep_post, kind="tef"), "uep")
    if fa_u.exit.reason is ExitReason.omega:
        assert fa_u.exit.t == fo.t[k_omega - 1] and not fa_u.exit.injection
    assert first_exit(fo, np.inf).t == fo.t[k_omega - 1]


def test_a_fallback_critical_energy_keeps_omega():
    """ieee39_inverters, fault at bus 3 cleared by tripping line 3-4: the fault-on
    trajectory has no exit point of its own, so pebs falls back to the closest UEP's level, a
    fault-independent V_cr. There the damping region is Omega itself, as for the criterion
    uep: the exit is Omega's, 8 ms before the exit the rule at the state would give."""
    model = energyfn.build_model(energyfn.load_case("ieee39_inverters"))
    sim = Simulator(model)
    sc = scenario(model, "fault3_trip3-4")
    fa = analyse_fault(sim, sc, energy_function(model, sc.sep_post, kind="tef"), "pebs")
    assert fa.source == "uep" and any("falls back" in m for m in fa.messages)
    fo = fa.fault_on
    k = int(np.argmax(fo.lambda_min <= 0))
    assert fo.lambda_min[k] <= 0
    assert fa.exit.reason is ExitReason.omega and not fa.exit.injection
    assert fa.exit.t == pytest.approx(fo.t[k - 1], abs=1e-12)     # the last sample inside
    at_state = first_exit(fo, fa.V_cr, at_state=True)
    assert at_state.t > fa.exit.t + 5e-3


def test_a_damping_that_is_not_finite_counts_as_an_exit():
    """first_exit at the state: a sample outside Omega whose damping could not be evaluated
    (NaN) is an exit, Omega's own rule; and lambda_min of a non-finite M is NaN, not the
    0 LAPACK may return for a NaN matrix."""
    from energyfn.verdict.faulton import AlongSamples, FaultOn
    from energyfn.simulation.annotate import energy_along

    t = np.arange(6) * 1e-3
    lam = np.array([1.0, 1.0, -1.0, -1.0, -1.0, -1.0])
    inj = np.array([np.nan, np.nan, -2.0, np.nan, 3.0, 3.0])
    fo = FaultOn(t, np.zeros((6, 2)), AlongSamples.known(np.zeros(6), lam, inj), np.zeros(6))
    ex = first_exit(fo, 1.0, at_state=True)
    assert ex.reason is ExitReason.omega and ex.t == pytest.approx(t[2])
    assert first_exit(fo, 1.0).t == pytest.approx(t[1])
    model = energyfn.build_model(energyfn.load_case("ieee14_mixed"))
    sep = energyfn.find_sep(model)
    E = energy_function(model, sep, kind="tef")
    X = np.vstack([sep.x, sep.x])
    X[1, 0] = np.nan
    lam2 = energy_along(E, X, with_rmax=False)[1]
    assert lam2[0] == pytest.approx(E.lambda_min(sep.delta)) and np.isnan(lam2[1])


def test_the_basin_test_is_a_return_within_one_span():
    """The exit point's test (C14) asks that the reduced angle flow be back within 0.1 rad
    of the SEP after one span; a slower flow counts as outside, by definition. With every
    GFM's D and J 400 times larger, the flow from a state 0.6 rad off is still more than
    0.1 rad away after one span, and the test says "left", although an independent
    integration (SciPy's LSODA on omega_b diag(K_P, 1/(D+J)) r(delta)) shows that the flow
    does return given time. Following such flows to the SEP was measured and not kept
    (docs/measurements.md: 4 false stables above kappa on the fresh-seed audit). A 2 pi
    copy of the SEP is not the SEP itself."""
    from scipy.integrate import solve_ivp
    from energyfn.verdict.exitpoint import BASIN_SPAN, BasinTest, angle_flow_end

    m0 = energyfn.build_model(energyfn.load_case("ieee14_mixed"))
    big = {k: 400 * float(m0.p0[m0.param_names.index(k)]) for k in m0.param_names
           if k.startswith("gfm") and k.endswith((".D", ".J"))}
    model = m0.with_params(big)
    sep = energyfn.find_sep(model)
    d0 = sep.delta + 0.6
    one = np.asarray(angle_flow_end(model)(x0=d0, p=model.layout.pack(
        BASIN_SPAN, sep.p, sep.iref, sep.net))["xf"])
    assert np.max(np.abs(one[:, -1] - sep.delta)) > 0.1          # not back after one span
    L = model.layout
    KP = sep.p[L.param("gfl.KP")]
    DJ = sep.p[L.param("gfm.D")] + sep.p[L.param("gfm.J")]
    scale = np.concatenate([KP, 1 / DJ])

    def flow(s, d):
        r = np.asarray(model.eq_residual(d, sep.p, sep.iref, sep.net)[0]).ravel()
        return model.omega_b * scale * r

    ref = solve_ivp(flow, (0.0, 64.0), d0, method="LSODA", rtol=1e-8, atol=1e-10)
    assert ref.success and np.max(np.abs(ref.y[:, -1] - sep.delta)) < 1e-3   # it returns
    basin = BasinTest(model, sep)
    assert basin.left(np.concatenate([d0, np.zeros(model.N)]))      # ... too slowly
    assert basin.returns(sep.delta + 0.01)
    copy = sep.delta.copy()
    copy[0] += 2 * np.pi
    assert not basin.returns(copy)
