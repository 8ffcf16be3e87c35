"""Sensitivities vs finite differences of the full recomputation; optimisation KKT checks, a
brute-force sweep, and simulated verification."""

import numpy as np
import pytest

import energyfn
from energyfn.analysis.energy import energy_function
from energyfn.data.faults import BusFault
from energyfn.design.optimize import optimize
from energyfn.design.sensitivity import sensitivity
from energyfn.verdict.status import ExitReason

PAPER = {"criterion": "uep", "energy": "paper"}     # what optimize differentiates


def _full(case, fault, tc):
    """mu, V_cr, V_tc and the energy CCT from scratch (new build, new SEP, new UEP)."""
    m = energyfn.build_model(case)
    a = energyfn.assess(m, fault, tc, criterion="uep", confirm_mode="never", energy="paper")
    assert a.exit_reason is ExitReason.V_cr  # the first exit is the V crossing here
    return np.array([a.mu, a.V_cr, a.V_tc, a.t_exit])


@pytest.mark.parametrize("fault", ["ug_sag", "bus4_fault"])
def test_sensitivities_match_central_differences(case1, fault):
    m = energyfn.build_model(case1)
    keys = ["gfm.D", "gfl.KP", "gfl.KI", "gfm.P", "gfl.Q", "gfm.J"]
    s = sensitivity(m, fault, 0.07, keys, **PAPER)
    assert len(s.params) == 12
    vals = case1.param_values()
    for k in s.params:
        h = 1e-5 * max(1.0, abs(vals[k]))
        fd = (_full(case1.with_params({k: vals[k] + h}), fault, 0.07)
              - _full(case1.with_params({k: vals[k] - h}), fault, 0.07)) / (2 * h)
        exact = np.array([s.d_mu[k], s.d_V_cr[k], s.d_V_tc[k], s.d_cct_energy[k]])
        assert np.allclose(exact, fd, rtol=1e-4, atol=1e-7), (k, exact, fd)
    # structure: D, K_P, K_I and J move neither the SEP nor the UEP, so not V_cr
    for k in ("gfm1.D", "gfm2.D", "gfl1.KP", "gfl2.KI", "gfm1.J"):
        assert s.d_V_cr[k] == pytest.approx(0.0, abs=1e-12)


def test_max_cct_over_damping_is_kkt_and_never_worse_in_simulation(model1):
    r = optimize(model1, "max-cct", vary=["gfm.D"], bounds={"gfm.D": (0.5, 20.0)},
                 faults=["ug_sag"], t_clear=0.07, energy="paper")
    assert r.success and r.status == "Solve_Succeeded"
    assert set(r.kkt["active_bounds"]) == {"gfm1.D", "gfm2.D"}
    assert r.params["gfm1.D"] == pytest.approx(20.0, abs=1e-5)
    # first-order conditions checked independently: at the upper bounds the exact
    # gradient of the energy CCT points outward (increasing D would still help)
    opt_case = model1.case.with_params(r.params)
    s = sensitivity(energyfn.build_model(opt_case), "ug_sag", 0.07, ["gfm.D"], **PAPER)
    assert s.d_cct_energy["gfm1.D"] > 0 and s.d_cct_energy["gfm2.D"] > 0
    # IPOPT's bound multipliers (CasADi sign: > 0 at an active upper bound) equal the exact
    # gradient of the scaled objective: lam = d(CCT)/dD / scale
    for k in ("gfm1.D", "gfm2.D"):
        lam = r.kkt["bound_multipliers"][k]
        assert lam > 0
        assert lam * r.kkt["objective_scale"] == pytest.approx(s.d_cct_energy[k], rel=1e-3)
    assert r.objective == pytest.approx(r.after["cct_energy"], rel=1e-6)
    assert r.after["cct_simulation"] >= r.before["cct_simulation"]
    assert r.after["mu"] > r.before["mu"]
    assert r.history[0] == pytest.approx(r.before["cct_energy"], rel=1e-6)


def test_one_parameter_min_damping_matches_brute_force(model1):
    mu_min = 0.3
    r = optimize(model1, "min-damping", vary=["gfm2.D"], bounds={"gfm2.D": (0.5, 20.0)},
                 faults=["ug_sag"], t_clear=0.07, mu_min=mu_min, verify=False,
                 energy="paper")
    assert r.success
    D_opt = r.params["gfm2.D"]
    def mu_at(D):                                         # from scratch, no sensitivities
        m = model1.with_params({"gfm2.D": D})
        ce = energyfn.critical_energy(m, energyfn.find_sep(m), boundary=False, energy=energy_function(m, energyfn.find_sep(m), kind="paper"))
        return energyfn.assess(m, "ug_sag", 0.07, critical=ce, criterion="uep",
                               confirm_mode="never", energy="paper").mu

    coarse = np.linspace(0.5, 20.0, 40)
    k = int(np.argmax([mu_at(D) >= mu_min for D in coarse]))
    fine = np.linspace(coarse[k - 1], coarse[k], 51)       # 0.01 spacing
    D_brute = fine[int(np.argmax([mu_at(D) >= mu_min for D in fine]))]
    assert D_brute - 0.01 <= D_opt <= D_brute + 1e-9
    # the constraint is active at the optimum, with a positive multiplier (KKT)
    s = sensitivity(energyfn.build_model(model1.case.with_params(r.params)), "ug_sag", 0.07,
                    ["gfm2.D"], **PAPER)
    assert s.mu == pytest.approx(mu_min, abs=1e-7)
    assert s.d_mu["gfm2.D"] > 0


def test_margin_and_pll_bound(model1):
    r = optimize(model1, "max-margin", vary=["gfm.D"], bounds={"gfm.D": (0.5, 20.0)},
                 verify=False, energy="paper")
    assert r.success
    m = energyfn.build_model(model1.case.with_params(r.params))
    sep = energyfn.find_sep(m)
    lam = energy_function(m, sep, kind="paper").lambda_min(sep.delta)
    assert r.objective == pytest.approx(lam, rel=1e-6)
    # with K_P free up to a large value, the pll-bound constraint keeps the SEP inside Omega
    r2 = optimize(model1, "max-cct", vary=["gfl.KP"], bounds={"gfl.KP": (0.01, 30.0)},
                  faults=["ug_sag"], constraints=["pll-bound"], verify=False, energy="paper")
    m2 = energyfn.build_model(model1.case.with_params(r2.params))
    sep2 = energyfn.find_sep(m2)
    assert energy_function(m2, sep2, kind="paper").lambda_min(sep2.delta) >= 1e-3 - 1e-7


def test_bad_optimize_input(model1):
    with pytest.raises(energyfn.ParameterError):
        optimize(model1, "max-fun")
    with pytest.raises(energyfn.ParameterError):
        optimize(model1, "max-mu", faults=["ug_sag"])              # needs t_clear
    with pytest.raises(energyfn.ParameterError):
        optimize(model1, "max-cct", constraints=["bogus"])


TRIP = BusFault(4, trip=(4, 5), name="fault4_trip4-5")


def test_trip_sensitivity_is_that_of_the_post_fault_system(model1):
    """Fault at bus 4 cleared by tripping 4-5: V, V_cr and mu of the post-fault network and
    SEP, equal to a fresh assess(criterion="uep"); d mu/dp equals a central difference of
    that assessment (recomputed from scratch: SEPs, post-fault SEP, UEP, trajectory)."""
    s = sensitivity(model1, TRIP, 0.05, ["gfm.D", "gfl.KP", "gfm.P"], **PAPER)
    a = energyfn.assess(model1, TRIP, 0.05, criterion="uep", confirm_mode="never", energy="paper")
    assert s.V_cr == pytest.approx(a.V_cr, rel=1e-8)
    assert s.mu == pytest.approx(a.mu, rel=1e-6)
    vals = model1.case.param_values()
    for k in s.params:
        h = 1e-5 * max(1.0, abs(vals[k]))
        mus = [energyfn.assess(model1.with_params({k: vals[k] + sg * h}), TRIP, 0.05,
                               criterion="uep", confirm_mode="never", energy="paper").mu for sg in (1, -1)]
        fd = (mus[0] - mus[1]) / (2 * h)
        assert s.d_mu[k] == pytest.approx(fd, rel=1e-2, abs=1e-7), (k, s.d_mu[k], fd)


def test_max_mu_over_a_trip_is_verified_on_the_post_fault_system(model1):
    """The optimum of mu over a fault-and-trip, re-evaluated independently (a new model
    with the optimal parameters, assess on its own post-fault network), is the value the
    optimiser reports and no worse than the start."""
    r = optimize(model1, "max-mu", vary=["gfm2.D"], bounds={"gfm2.D": (0.5, 20.0)},
                 faults=[TRIP], t_clear=0.05, energy="paper")
    assert r.success
    fresh = energyfn.build_model(model1.case.with_params(r.params))
    mu = energyfn.assess(fresh, TRIP, 0.05, criterion="uep", confirm_mode="never", energy="paper").mu
    assert mu == pytest.approx(r.objective, rel=1e-5)
    assert r.after["mu"] == pytest.approx(mu, rel=1e-9)
    assert r.after["mu"] >= r.before["mu"] - 1e-9


def test_optimize_refuses_a_paper_V_that_certifies_nothing():
    """ieee39_mixed (machines, lossy): the paper's V has no positive V_cr at the closest UEP
    (C4), so there is no energy CCT to maximise. The refusal names the reason; before, the
    energy CCT search compared V with None (a TypeError traceback)."""
    from energyfn.analysis.critical import critical_energy

    m = energyfn.build_model(energyfn.load_case("ieee39_mixed"))
    sep = energyfn.find_sep(m)
    ce = critical_energy(m, sep, energy=energy_function(m, sep, kind="paper"), boundary=False)
    assert ce.V_uep is not None and ce.V_uep <= 0           # independent of optimize
    with pytest.raises(energyfn.ConvergenceError, match="certifies nothing"):
        optimize(m, "max-cct", vary=("gfm.D",), bounds={"gfm.D": (0.1, 20.0)},
                 faults=["bus16"], verify=False, energy="paper")


def test_max_cct_refuses_an_energy_cct_that_the_v_crossing_does_not_set():
    """ieee39_inverters, bolted fault at bus 16: the energy CCT (paper's V, uep) is the exit
    from the damping region Omega, before V reaches V_cr; max-cct moves the V crossing only,
    so the run would walk D to its bounds with the reported CCT unchanged. It is refused
    with the reason, and the exits are those of the verdict (cct, independently)."""
    m = energyfn.build_model(energyfn.load_case("ieee39_inverters"))
    r = energyfn.critical_clearing_time(m, "bus16_fault", "energy", criterion="uep",
                                        energy="paper", confirm=False)
    assert r.exit_reason is ExitReason.omega
    with pytest.raises(energyfn.ConvergenceError, match="flat in the varied parameters"):
        optimize(m, "max-cct", vary=("gfm.D",), faults=["bus16_fault"], verify=False,
                 energy="paper")


# ---- the worst case on the energy verdict (the default: tef, pebs-cuep; C27) ----------
WORST39 = ["fault16_trip16-17", "fault17_trip16-17"]


@pytest.fixture(scope="module")
def worst39():
    m = energyfn.build_model(energyfn.load_case("ieee39_mixed"))
    return m, optimize(m, "max-cct", vary=["gfm.D", "gfl.KP", "gfl.KI"], faults=WORST39)


def test_the_worst_simulated_cct_of_a_grid_with_machines_rises(worst39):
    """ieee39_mixed (five machines): raising the worst energy CCT over two line trips by the
    inverters' D and PLL gains raises the worst simulated CCT (bisection by simulation,
    before and after, independent of the energy method) by more than 2 ms; gfm.D moves the
    two inverters only; the reported optimum is the energy CCT a fresh build computes."""
    m, r = worst39
    assert (r.solver, r.energy_function, r.criterion) == ("slp", "tef", "pebs-cuep")
    assert set(r.params) == {"gfm1.D", "gfm2.D", "gfl1.KP", "gfl2.KP", "gfl1.KI", "gfl2.KI"}
    ver = r.verification
    assert ver["simulated_min_after"] >= ver["simulated_min_before"] + 2e-3, ver
    for row in ver["rows"]:
        assert row["simulated_after"] >= row["simulated_before"], row
    fresh = energyfn.build_model(m.case.with_params(r.params))
    worst = min(energyfn.critical_clearing_time(fresh, f, "energy", confirm=False).cct_energy
                for f in WORST39)
    assert r.objective == pytest.approx(worst, rel=1e-9)
    assert r.objective > r.before["objective"]
    assert r.before["objective"] == pytest.approx(min(
        energyfn.critical_clearing_time(m, f, "energy", confirm=False).cct_energy
        for f in WORST39), rel=1e-9)


def test_a_flat_worst_case_is_reported_and_not_walked_to_the_bounds(model1):
    """ieee14_mixed fault at 9, trip 9-10: no exit within the 2 s horizon, so the energy
    CCT is capped there whatever D is: reported as flat, the parameters stay."""
    r = optimize(model1, "max-cct", vary=["gfm.D"], faults=["fault9_trip9-10"], verify=False)
    assert r.status == "flat" and not r.success and r.iterations == 0
    assert "zero gradient" in r.message
    vals = model1.case.param_values()
    assert all(r.params[k] == pytest.approx(vals[k]) for k in r.params)


def test_a_worst_case_without_a_derivative_is_refused():
    """ieee9_mixed bolted fault at bus 7: the default verdict's first exit is where the
    trajectory leaves Omega (a 1 ms sample, no derivative): refused with the reason;
    machines' keys are refused where the case has none; constraints belong to --energy
    paper."""
    m = energyfn.build_model(energyfn.load_case("ieee9_mixed"))
    r = energyfn.critical_clearing_time(m, "bus7_fault", "energy", confirm=False)
    assert r.exit_reason is ExitReason.omega
    with pytest.raises(energyfn.ConvergenceError, match="not differentiable"):
        optimize(m, "max-cct", vary=["gfm.D"], faults=["bus7_fault"], verify=False)
    with pytest.raises(energyfn.ParameterError, match="no synchronous machines"):
        optimize(m, "max-cct", vary=["sg.D"], faults=["ug_sag"], verify=False)
    with pytest.raises(energyfn.ConvergenceError, match="violates the constraints"):
        optimize(m, "max-cct", vary=["gfm.D"], faults=["ug_sag"], t_clear=0.05,
                 constraints=["mu>=0.999"], verify=False)
    # a parameter with no range to vary in (a set-point at 0 has no default one): refused,
    # not a NaN step
    with pytest.raises(energyfn.ParameterError, match="no range"):
        optimize(m, "max-cct", vary=["gfm.D"], bounds={"gfm.D": (3.0, 3.0)},
                 faults=["ug_sag"], verify=False)


def test_the_worst_case_keeps_its_constraints(model1):
    """max-cct over two faults subject to mu >= 0.5 at t_c = 0.05 s for both and the PLL
    bound (M(delta^s) >= 1e-3 I, C27): at the optimum, recomputed from a fresh build, both
    hold, and the worst energy CCT did not fall."""
    r = optimize(model1, "max-cct", vary=["gfm.D", "gfl.KP"], faults=["ug_sag", "bus4_fault"],
                 t_clear=0.05, constraints=["mu>=0.5", "pll-bound"], verify=False)
    fresh = energyfn.build_model(model1.case.with_params(r.params))
    for f in ("ug_sag", "bus4_fault"):
        a = energyfn.assess(fresh, f, 0.05, confirm_mode="never")
        assert a.mu >= 0.5 - 1e-9, (f, a.mu)
    sep = energyfn.find_sep(fresh)
    assert energy_function(fresh, sep).lambda_min(sep.delta) >= 1e-3 - 1e-9
    assert r.objective >= r.before["objective"]
