"""GFL fault ride-through (docs/method.md C21): the riding GFLs' currents against the
unreduced network solved by scipy with the ride-through law written out here, non-binding
settings change nothing, binding ones hold the current at i_max and change the CCT, q- and
d-priority differ as they should, the idle bound of the certificate attacked, and bad
input."""

import json
from dataclasses import replace

import numpy as np
import pytest

import energyfn
from energyfn.verdict.cct import cct_simulation
from energyfn.analysis.certificate import idle_certificate, local_certificate
from energyfn.model.limits import with_mode
from energyfn.simulation.scenario import scenario
from energyfn.simulation.simulate import Simulator
from energyfn.verdict.status import Basis
from helpers import assert_non_binding, attack_idle_bound, network_solution, write_case


def _law(v, I0, imax, kq, vth, prio):
    """The ride-through references at |u| = v, from the equations of C21 (q-priority's
    circle rounded by e = 0.05 i_max at i_q = -i_max)."""
    iq = I0.imag - kq * max(0.0, vth - v)
    if prio == "q":
        iq = min(max(iq, -imax), imax)
        e = 0.05 * imax
        i_d = np.sign(I0.real) * min(abs(I0.real), np.sqrt(imax**2 - iq**2 + e**2) - e)
    else:
        i_d = min(max(I0.real, -imax), imax)
        room = np.sqrt(max(imax**2 - i_d**2, 0.0))
        iq = min(max(iq, -room), room)
    return i_d + 1j * iq


def _riding(case, **kw):
    c = case.with_params({f"gfl.{k}": v for k, v in kw.items() if k != "priority"})
    if "priority" in kw:
        c = replace(c, gfl=tuple(replace(g, priority=p) for g, p in zip(c.gfl, kw["priority"])))
    return c


@pytest.fixture(scope="module")
def rt_model(case1):
    return energyfn.build_model(_riding(case1, i_max=1.0))


def test_riding_currents_equal_the_unreduced_network_arithmetic(case1):
    """v_th above the operating voltage, so both GFLs ride through at the SEP's angles
    (GFL1 q-priority, saturated; GFL2 d-priority): the model's GFL currents, u_q, |u| and
    P_M equal the unreduced network solved with numpy, the law of C21 applied to v° (the
    voltage with every GFL at its fixed reference), to 1e-9; with GFM2 current-limited at
    the same time as well (i_max along the current its setpoint draws, at both stages)."""
    c = _riding(case1, i_max=0.7, v_th=1.25, k_q=3.0, priority=("q", "d"))
    c = c.with_params({"gfm2.i_max": 0.6})
    m = energyfn.build_model(c)
    sep = energyfn.find_sep(energyfn.build_model(case1))
    x = sep.x.copy()
    x[:m.N] += np.array([0.2, -0.1, 0.3, -0.4])
    I0 = sep.iref[:2] + 1j * sep.iref[2:]

    def solve(iref, gfm2_limited):
        src = [None, None]
        if gfm2_limited:
            r = network_solution(c, x, iref, src)
            src[1] = 0.6 * r[1][r[3][1]] / abs(r[1][r[3][1]])
        return network_solution(c, x, iref, src)

    for mode in ((False, True, True), (True, True, True)):
        p = with_mode(m, m.p0, mode)
        marg, iM_abs, iL_dq, resid = (np.asarray(v).ravel()
                                      for v in m.limiter(x, p, sep.iref, m.net0))
        out = m.outputs(x, p, sep.iref, m.net0)
        u_q, u_abs, P_M = (np.asarray(out[k]).ravel() for k in (1, 2, 3))
        iM = np.asarray(out[4]).ravel() + 1j * np.asarray(out[5]).ravel()
        u0, _, gfl, _ = solve(sep.iref, mode[0])
        v0 = np.abs(u0[gfl])
        ii = np.array([_law(v0[k], I0[k], 0.7, 3.0, 1.25, "qd"[k]) for k in range(2)])
        u, inj, gfl, gfm = solve(np.concatenate([ii.real, ii.imag]), mode[0])
        assert np.allclose(ii, iL_dq[:2] + 1j * iL_dq[2:], atol=1e-9)
        assert np.allclose(np.abs(u[gfl]), u_abs, atol=1e-9)
        assert np.allclose((u[gfl] * np.exp(-1j * x[:2])).imag, u_q, atol=1e-9)
        assert np.allclose(inj[gfm], iM, atol=1e-9)
        assert np.allclose((u[gfm] * np.conj(inj[gfm])).real, P_M, atol=1e-9)
        assert np.allclose(marg[-2:], 1.25 - v0, atol=1e-9)
        assert ii[0] == pytest.approx(-0.7j, abs=1e-12)       # q first: all reactive
        assert ii[1].real == I0[1].real and ii[1].imag < I0[1].imag   # d kept, q boosted
        assert np.all(np.abs(u[gfl]) > v0)                     # the boost supports |u|
        assert resid < 1e-9


def test_non_binding_ride_through_changes_nothing(case1, model1):
    """v_th below every GFL voltage of the run and i_max far above every current: the same
    trajectory (to 1e-9), verdict and V(t_c), no ride-through interval."""
    quiet = energyfn.build_model(_riding(case1, i_max=100.0, v_th=0.02))
    tr = assert_non_binding(model1, quiet)
    assert tr.extra["limiter"]["active"] == {"GFL1": [], "GFL2": []}


def test_binding_ride_through_holds_the_current_and_changes_the_cct(case1, model1, rt_model):
    """Bus-4 fault: both GFLs ride through from the fault instant, their current at i_max
    (never above), and their reactive output Q = -|u| i_q above the fixed-reference one
    during the fault; q- and d-priority give different fault-on active currents; the
    simulated CCT moves."""
    sc0, sc1 = scenario(model1, "bus4_fault"), scenario(rt_model, "bus4_fault")
    free = Simulator(model1).run(sc0, 0.06, 2.0, with_energy=False)
    tr = Simulator(rt_model).run(sc1, 0.06, 2.0, with_energy=False)
    spans = tr.extra["limiter"]["active"]
    assert spans["GFL1"][0][0] == 0.0 and spans["GFL2"][0][0] == 0.0
    pk = tr.extra["limiter"]["peak_current"]
    assert 0.95 < pk["GFL1"] <= 1.0 + 1e-9 and 0.95 < pk["GFL2"] <= 1.0 + 1e-9
    k = int(np.searchsorted(tr.t, 0.03))
    p = with_mode(rt_model, sc1.p_fault, (True, True))
    out = rt_model.outputs(tr.x[k], p, sc1.sep_pre.iref, sc1.net_fault)
    o0 = model1.outputs(free.x[int(np.searchsorted(free.t, 0.03))], sc0.p_fault,
                        sc0.sep_pre.iref, sc0.net_fault)
    iL = np.asarray(rt_model.limiter(tr.x[k], p, sc1.sep_pre.iref, sc1.net_fault)[2]).ravel()
    assert np.all(np.hypot(iL[:2], iL[2:]) > np.hypot(sc1.sep_pre.iref[:2], sc1.sep_pre.iref[2:]))
    assert np.all(np.asarray(out[2]).ravel() > np.asarray(o0[2]).ravel())  # voltage support
    d_model = energyfn.build_model(_riding(case1, i_max=1.0, priority=("d", "d")))
    dq = [np.asarray(mm.limiter(tr.x[k], with_mode(mm, sc1.p_fault, (True, True)),
                                sc1.sep_pre.iref, sc1.net_fault)[2]).ravel()
          for mm in (rt_model, d_model)]
    sat = np.hypot(dq[0][:2], dq[0][2:]) > 1 - 1e-9          # GFL2 saturated here
    assert sat[1] and dq[0][1] < sc1.sep_pre.iref[1] - 0.02   # q first: active current cut
    assert dq[1][1] == pytest.approx(sc1.sep_pre.iref[1])    # d first: active current kept
    assert dq[1][3] > dq[0][3]                               # ... less reactive current
    c0 = cct_simulation(Simulator(model1), sc0, t_max=0.3, tol=1e-3)[0]
    c1 = cct_simulation(Simulator(rt_model), sc1, t_max=0.3, tol=1e-3)[0]
    assert c0 is not None and c1 is not None and abs(c1 - c0) > 2e-3


def test_idle_level_keeps_every_gfl_above_its_threshold_attacked(case1):
    """Inside the cut ellipsoid no GFL rides through: 40 L-BFGS-B minimisations of the
    GFLs' |u_L| over it stay above v_th (v_th = 0.95, close to the operating voltages, so
    the cut is the GFLs' and not the certificate's own level)."""
    m = energyfn.build_model(_riding(case1, i_max=1.0, v_th=0.95))
    sep = energyfn.find_sep(m)
    cert = local_certificate(m, sep)
    cut = idle_certificate(m, sep, cert)
    assert 0 < cut.c < cert.c
    worst = attack_idle_bound(m, sep, cut, starts=40, seed=5)
    assert worst < 0


def test_ride_through_bad_input_and_reports(tmp_path, case1):
    from energyfn.cli.app import app
    from typer.testing import CliRunner

    run = CliRunner().invoke
    for body, what in (("k_q = 2.0", "needs the GFL's current limit"),
                       ("i_max = 1.0\npriority = \"x\"", "'d' or 'q'"),
                       ("i_max = 1.0\nv_th = 0.0", "v_th must be in"),
                       ("i_max = 1.0\nk_q = -1.0", "k_q must be >= 0"),
                       ("i_max = 1.0\nkq = 2.0", "k_q"),
                       ("i_max_rated = 1.1", "needs the inverter's rating S_n")):
        p = write_case(tmp_path, gfl_buses=(4,), gfm_buses=(3,))
        p.write_text(p.read_text().replace("KI = 20.0", "KI = 20.0\n" + body))
        r = run(app, ["info", str(p)])
        assert r.exit_code == 2 and what in r.output and "gfl[0]" in r.output, r.output
        assert "Traceback" not in r.output
    r = run(app, ["simulate", "ieee14_mixed", "--fault", "bus4_fault", "--tc", "0.05",
                  "--set", "gfl.i_max=1.0", "--set", "gfl.v_th=1.2"])
    assert r.exit_code == 2 and "below its ride-through threshold v_th = 1.2" in r.output
    r = run(app, ["simulate", "ieee14_mixed", "--fault", "bus4_fault", "--tc", "0.05",
                  "--set", "gfl.i_max=0.5"])
    assert r.exit_code == 2 and "GFL1 needs |i| = 0.6375" in r.output, r.output
    # |I0| = 0.6375 < 0.65, but the q-priority room there, sqrt(0.65^2 - 0.41^2 + e^2) - e
    # = 0.473 (e = 0.0325), is below i_d = 0.488: refused; 0.7 leaves room 0.537, accepted
    r = run(app, ["simulate", "ieee14_mixed", "--fault", "bus4_fault", "--tc", "0.05",
                  "--set", "gfl1.i_max=0.65"])
    assert r.exit_code == 2 and "i_d = 0.4881" in r.output, r.output
    r = run(app, ["simulate", "ieee14_mixed", "--fault", "bus4_fault", "--tc", "0.05",
                  "--set", "gfl1.i_max=0.7", "--t-end", "1"])
    assert r.exit_code == 0, r.output
    r = run(app, ["sensitivity", "ieee14_mixed", "--fault", "bus4_fault", "--tc", "0.05",
                  "--set", "gfl.i_max=2"])
    assert r.exit_code == 2 and "not differentiated" in r.output
    r = run(app, ["simulate", "ieee14_mixed", "--fault", "bus4_fault", "--tc", "0.05",
                  "--set", "gfl.i_max=1.0", "--t-end", "1", "--json"])
    s = json.loads(r.output)
    assert s["i_max"] == {"GFL1": 1.0, "GFL2": 1.0}
    assert s["limiter_active"]["GFL1"][0][0] == 0.0 and s["peak_current"]["GFL1"] <= 1 + 1e-9
    info = json.loads(run(app, ["info", "ieee14_mixed", "--json", "--set",
                                "gfl2.i_max=1.0"]).output)
    rows = [d for d in info["devices"] if d["kind"] == "GFL"]
    assert rows[0]["i_max"] is None and rows[1]["k_q"] == 2.0 and rows[1]["priority"] == "q"


def test_ride_through_with_gfm_limiters_in_one_run(case1):
    """Both kinds at once on the bus-4 fault: GFMs saturated at 1.5x their operating current,
    GFLs riding through; every current within its limit, both kinds active, the default
    verdict reached (decided by the confirmation, never by energy alone)."""
    c = _riding(case1, i_max=1.0).with_params({"gfm.i_max": [0.795, 1.338]})
    m = energyfn.build_model(c)
    sc = scenario(m, "bus4_fault")
    sim = Simulator(m)
    tr = sim.run(sc, 0.04, 3.0, with_energy=False)
    assert tr.status == "success"
    lim = tr.extra["limiter"]
    for name, cap in lim["i_max"].items():
        assert lim["peak_current"][name] <= cap + 1e-9
    assert all(lim["active"][k] for k in ("GFM1", "GFM2", "GFL1", "GFL2"))
    a = energyfn.assess(m, "bus4_fault", 0.04, simulator=sim)
    assert a.predicted in ("stable", "unstable")
    assert a.basis_code in (Basis.certified_simulation, Basis.simulation_slip,
                            Basis.simulation_no_slip)         # decided by the simulation
