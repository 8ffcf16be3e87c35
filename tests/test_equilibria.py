"""SEP: the paper's Table II, a single GFM against the infinite bus in closed form, errors."""

import numpy as np
import pytest

import energyfn
from helpers import write_case

# Table II of the paper (delta_L1, delta_L2, delta_M1, delta_M2); NOTES: within ~0.1 rad
TABLE_II = {"case1": (-0.0593, -0.0271, -0.1401, -0.1659),
            "case2": (-0.0153, 0.0703, 0.0116, -0.0533),
            "case3": (-0.0870, -0.1517, -0.1894, -0.2033)}


@pytest.mark.parametrize("variant", sorted(TABLE_II))
def test_table_II_sep(variant):
    model = energyfn.build_model(energyfn.load_case("ieee14_mixed").variant(variant))
    sep = energyfn.find_sep(model)
    assert sep.stable and sep.residual < 1e-10
    assert np.max(np.abs(sep.delta - np.array(TABLE_II[variant]))) < 0.1
    # which inverter leads and which lags is the paper's (a 0.1 rad band alone would let
    # angles swap)
    assert np.array_equal(np.argsort(sep.delta), np.argsort(TABLE_II[variant]))
    assert np.allclose(sep.x[model.N:], 0)
    # the GFL fixed point: each GFL delivers its P_ref and Q_ref at its own |u_L|
    out = model.outputs(sep.x, model.p0, sep.iref, model.net0)
    u_abs = np.asarray(out[2]).ravel()
    Id, Iq = sep.iref[:2], sep.iref[2:]
    assert np.allclose(Id * u_abs, [g.P for g in model.case.gfl], atol=1e-12)
    assert np.allclose(-Iq * u_abs, [g.Q for g in model.case.gfl], atol=1e-12)
    # spectrum of NOTES: PLL modes about -40 +- 80j, GFM modes about -1.3 +- 35j
    assert np.sum(np.abs(sep.eigenvalues.real + 1.34) < 0.1) == 4


def test_single_gfm_against_infinite_bus_closed_form(tmp_path):
    case = energyfn.load_case(write_case(tmp_path, gfm_buses=(2,)))
    model = energyfn.build_model(case)
    sep = energyfn.find_sep(model)
    rn = model.network
    G, Gg, Bg = rn.Y_Mt[0, 0].real, rn.Y_Mgt[0].real, rn.Y_Mgt[0].imag
    g = case.gfm[0]
    # P = G U^2 + U Ug |Yg| cos(delta - phi), phi = atan2(Bg, Gg); stable branch dP/ddelta > 0
    phi = np.arctan2(Bg, Gg)
    c = (g.P - G * g.U**2) / (g.U * case.slack.U * np.hypot(Gg, Bg))
    delta = phi - np.arccos(c)
    delta = (delta + np.pi) % (2 * np.pi) - np.pi
    assert abs(sep.delta[0] - delta) < 1e-10
    # the swing mode in closed form: J s^2 + D s + omega_b K = 0, K = dP/ddelta
    K = g.U * case.slack.U * np.hypot(Gg, Bg) * np.sin(phi - delta)
    s = np.roots([g.J, g.D, model.omega_b * K])
    assert np.allclose(np.sort_complex(sep.eigenvalues), np.sort_complex(s), atol=1e-8)


def test_nonconverged_sep_is_reported(model1):
    p = model1.params({"gfm.P": [30.0, 30.0]})
    with pytest.raises(energyfn.ConvergenceError) as ei:
        energyfn.find_sep(model1, p=p)
    assert "residual" in str(ei.value) and ei.value.residual is not None


def test_unstable_equilibrium_is_reported(model1, sep1):
    x0 = sep1.x.copy()
    x0[3] = -2.7                     # near the GFM2-flip UEP of the paper's Table II
    with pytest.raises(energyfn.UnstableEquilibriumError) as ei:
        energyfn.find_sep(model1, x0=x0)
    eq = ei.value.equilibrium
    assert eq.type >= 1 and eq.residual < 1e-10


def test_batched_newton_equals_the_scalar_one(model1, sep1):
    """newton_many (all seeds in one mapped call per step, the solve inside CasADi) takes
    the same damped steps as newton() seed by seed: same convergence, same points."""
    from energyfn.analysis.equilibria import (equilibrium_residuals, newton, newton_many,
                                     structured_seeds)

    seeds = np.array(structured_seeds(model1, sep1))
    seeds = np.vstack([seeds, sep1.delta + np.random.default_rng(3).uniform(-3, 3, (40, 4))])
    Z, ok = newton_many(equilibrium_residuals(model1, sep1), seeds, tol=1e-11, max_iter=20,
                        max_backtracks=4)

    def fun(d):
        r, J = model1.eq_residual(d, sep1.p, sep1.iref, sep1.net)
        return np.asarray(r).ravel(), np.asarray(J)

    agree = 0
    for s, z, o in zip(seeds, Z, ok):
        zs, _, _, os_ = newton(fun, s, tol=1e-11, max_iter=20, max_backtracks=4)
        if o and os_:
            assert np.max(np.abs(z - zs)) < 1e-8
            agree += 1
        else:
            assert o == os_
    assert agree > 20


def test_evaluate_many_equals_pointwise_calls(model1, sep1):
    """Mapped evaluation in chunks (padded last chunk) equals one call per point."""
    from energyfn.model.model import evaluate_many

    D = sep1.delta + np.random.default_rng(1).normal(size=(23, 4))     # 16 + 4 + 3 padded
    r, J = evaluate_many(model1.memo, model1.eq_residual, D, sep1.p, sep1.iref, sep1.net)
    assert r.shape == (23, 4, 1) and J.shape == (23, 4, 4)
    for k in range(23):
        r1, J1 = model1.eq_residual(D[k], sep1.p, sep1.iref, sep1.net)
        assert np.array_equal(r[k, :, 0], np.asarray(r1).ravel())
        assert np.array_equal(J[k], np.asarray(J1))


def test_table_II_changes_between_variants():
    """The variants differ only in parameters and dispatch on one network, so the network's
    discrepancy with the paper's (NOTES: SEPs within ~0.1 rad) is common to all three and
    cancels in their differences: case2 - case1 and case3 - case1 match the paper's to
    0.005 rad (10x finer than the band, 50x the paper's printed precision of 1e-4)."""
    case = energyfn.load_case("ieee14_mixed")
    d = {v: energyfn.find_sep(energyfn.build_model(case.variant(v))).delta for v in TABLE_II}
    for v in ("case2", "case3"):
        ours = d[v] - d["case1"]
        paper = np.array(TABLE_II[v]) - np.array(TABLE_II["case1"])
        assert np.max(np.abs(ours - paper)) < 0.005, (v, ours, paper)


def test_undamped_machines_are_marginal_not_refused(tmp_path):
    """D = 0 (PSS/E and ANDES data carry it): the SEP's eigenvalues are purely imaginary up
    to round-off (measured 8.9e-16 + 11.1j). They are classed marginal by the documented
    tolerance (1e-10 of the spectral radius), not unstable; a run never settles, so a run
    without a slip is 'stable by simulation', labelled apart from a proved verdict."""
    from typer.testing import CliRunner

    from energyfn.cli.app import app
    from energyfn.analysis.equilibria import round_off
    from energyfn.simulation.options import Outcome
    from energyfn.verdict.status import Basis, ConfirmationResult, Verdict
    from energyfn.workflows.validate import DEFAULT_VERDICT, validate
    from helpers import MODELS

    out = tmp_path / "d0.toml"
    r = CliRunner().invoke(app, ["case", "new", str(MODELS / "case14.m"), "--out", str(out)])
    assert r.exit_code == 0, r.output
    out.write_text(out.read_text().replace("\nD = 1.0", "\nD = 0.0", 1))
    model = energyfn.build_model(energyfn.load_case(out))
    assert all(g.D == 0 for g in model.case.gfm)
    sep = energyfn.find_sep(model)
    lam = sep.eigenvalues
    assert sep.marginal and not sep.stable and sep.type == 0
    assert np.max(np.abs(lam.real)) < round_off(lam)                       # conservative
    tr = energyfn.simulate(model, "bus4", 0.1, 5.0)
    assert tr.outcome.value == "no_slip_undamped"
    a = energyfn.assess(model, "bus4", 0.1)
    assert a.predicted is Verdict.stable and a.basis_code is Basis.simulation_no_slip
    assert "not a proof" in a.basis                              # said to the reader
    # no angle slipped on the run (read off the states, not the classifier)
    N = model.N
    assert np.max(np.abs(tr.x[:, :N] - tr.x[0, :N])) < 2 * np.pi
    # validate confirms by assess's rule (issue 38): an undamped run with no slip within the
    # confirmation's horizon is stable by simulation, no longer uncertified; the
    # confirmation itself decides nothing (certified None), so the old rule said uncertified
    assert a.confirmation.result is ConfirmationResult.no_slip
    assert a.confirmation.certified is None
    v = validate(model, ["bus4"], [0.1], criteria=["pebs"], t_end=5.0, with_cct=False)
    assert v.rows[0].verdict[DEFAULT_VERDICT] is Verdict.stable
    assert v.rows[0].outcome is Outcome.no_slip_undamped
    assert v.counts["bus4"][DEFAULT_VERDICT]["true_stable"] == 1


def test_an_unstable_equilibrium_is_not_marginal(model1, sep1):
    """The tolerance does not hide a real instability: the closest UEP (a type-1 saddle)
    keeps its unstable mode, is neither stable nor marginal."""
    uep = energyfn.critical_energy(model1, sep1).uep.eq
    assert uep.type >= 1 and not uep.stable and not uep.marginal
    assert np.max(uep.eigenvalues.real) > 1.0
