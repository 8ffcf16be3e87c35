"""Sensitivities of the default verdict (the transient energy function with pebs-cuep)
against central finite differences of assess, recomputed from scratch at p +- h (new
model, SEPs, exit point, controlling UEP, trajectory): a controlling-UEP V_cr on a grid with
machines, the exit point's V_cr where the reduced flow is fast (the stable manifold of a
saddle) and where it is slow (the one-span radius), a machine slack with a fault-and-trip,
current limiters that do not act and one that does."""

import numpy as np
import pytest

import energyfn
from energyfn.design.params import design_params
from energyfn.design.sensitivity import sensitivity
from energyfn.network.machines import case_toml
from energyfn.verdict.exitpoint import EXIT_TOL
from helpers import MODELS, assessed_from_scratch

QUANTITIES = ("V_cr", "V_tc", "t_exit", "mu")


def _check(case, fault, tc, keys, *, step=1e-2, exit_tol=EXIT_TOL, source,
           energy="tef", criterion="pebs-cuep"):
    """Every derivative within 2 % (or 1e-6) of the central difference at relative step
    ``step``, the source of V_cr unchanged at both ends; returns the sensitivity."""
    m = energyfn.build_model(case)
    s = sensitivity(m, fault, tc, keys) if (energy, criterion) == ("tef", "pebs-cuep") else \
        sensitivity(m, fault, tc, keys, energy=energy, criterion=criterion)
    assert (s.energy_function, s.criterion, s.source) == (energy, criterion, source)
    assert not s.not_differentiable, s.not_differentiable
    vals = {d.name: d.value(m.p0) for d in design_params(m, s.params)}
    exact = {"V_cr": s.d_V_cr, "V_tc": s.d_V_tc, "t_exit": s.d_cct_energy, "mu": s.d_mu}
    checked = 0
    for k in s.params:
        h = step * abs(vals[k])
        (up, su), (dn, sd) = (assessed_from_scratch(case.with_params({k: vals[k] + sg * h}),
                                                    fault, tc, exit_tol, energy, criterion)
                              for sg in (1, -1))
        assert su == sd == source, (k, su, sd)
        for q in QUANTITIES:
            if up[q] is None:               # mu after an exit before t_c: none either way
                assert exact[q][k] is None and dn[q] is None
                continue
            fd = (up[q] - dn[q]) / (2 * h)
            assert exact[q][k] == pytest.approx(fd, rel=0.02, abs=1e-6), (k, q, exact[q][k], fd)
            checked += 1
    assert checked >= 3 * len(s.params)
    return s


def test_a_controlling_uep_level_on_a_grid_with_machines():
    """ieee39_mixed: two GFM, two GFL and five machines (gfm3-gfm7); V_cr is the controlling
    UEP's, moved by the implicit function theorem; the assess defaults, step 1e-2."""
    s = _check(energyfn.load_case("ieee39_mixed"), "bus16", 0.1, ["gfm.D", "gfl.KP"],
               source="cuep")
    # a damping moves no equilibrium: V_cr's derivative in D is zero, V(t_c)'s is not
    assert all(abs(s.d_V_cr[k]) < 1e-12 for k in s.params if k.endswith(".D"))
    assert any(abs(s.d_V_tc[k]) > 1e-4 for k in s.params if k.endswith(".D"))


def test_the_exit_point_where_the_reduced_flow_is_fast():
    """ieee14_mixed bus 4: V_cr is the exit point's potential; the flows from either side of
    it part at a saddle, and its condition is the saddle's stable manifold. Step 1e-3 (V_cr
    is curved in p at 1e-2 here) and the exit point to 1e-9 s."""
    _check(energyfn.load_case("ieee14_mixed"), "bus4_fault", 0.05,
           ["gfm.D", "gfl.KP", "gfm.P"], step=1e-3, exit_tol=1e-9, source="pebs")
    # the same exit point on the paper's V (criterion pebs)
    _check(energyfn.load_case("ieee14_mixed"), "bus4_fault", 0.05, ["gfm2.D", "gfl1.KP"],
           step=1e-3, exit_tol=1e-9, source="pebs", energy="paper", criterion="pebs")


@pytest.fixture(scope="module")
def case39_machine_slack(tmp_path_factory):
    """What `energyfn case new models/case39.m --gfm 30,32 --gfl 33,34 --slack machine`
    writes: no infinite bus, six machines."""
    p = tmp_path_factory.mktemp("c39s") / "c39s.toml"
    p.write_text(case_toml(str(MODELS / "case39.m"), gfm=(30, 32), gfl=(33, 34),
                           slack_kind="machine"))
    return energyfn.load_case(p)


def test_a_machine_slack_with_a_fault_and_trip(case39_machine_slack):
    """Centre of inertia (C23), a fault at bus 4 cleared by tripping 4-5: the post-fault SEP
    and its frame frequency follow p; V_cr is the exit point's where the reduced flow is
    slow (the one-span radius of the basin test)."""
    c = case39_machine_slack
    assert energyfn.build_model(c).coi
    _check(c, "fault4_trip4-5", 0.1, ["gfm1.D", "gfl.KP", "gfm1.P"], step=1e-3,
           exit_tol=1e-9, source="pebs")


def test_a_machine_slack_with_a_controlling_uep(case39_machine_slack):
    _check(case39_machine_slack, "bus16", 0.1, ["gfm.D", "gfl2.KP"], source="cuep")


def test_limiters_that_do_not_act_and_one_that_does(case1):
    """i_max far above the fault current: the same derivatives as without limiters (those
    are checked against finite differences of assess on this case and fault in
    test_the_exit_point_where_the_reduced_flow_is_fast), through the limited model's own
    parameters and idle-mode integrator; a limiter that acts during the fault is refused
    by name."""
    keys = ["gfm.D", "gfl.KP"]
    free = sensitivity(energyfn.build_model(case1), "bus4_fault", 0.05, keys)
    loose = sensitivity(energyfn.build_model(case1.with_params({"gfm.i_max": [50.0, 50.0]})),
                        "bus4_fault", 0.05, keys)
    for k in free.params:
        assert loose.d_V_cr[k] == pytest.approx(free.d_V_cr[k], rel=1e-6, abs=1e-12)
        assert loose.d_cct_energy[k] == pytest.approx(free.d_cct_energy[k], rel=1e-6,
                                                      abs=1e-12)
    tight = energyfn.build_model(case1.with_params({"gfm.i_max": [0.8, 1.3]}))
    with pytest.raises(energyfn.ParameterError, match="current limiter acts"):
        sensitivity(tight, "bus4_fault", 0.05, keys)


def test_what_is_not_differentiated_is_said():
    """The boundary candidate (ieee9_mixed bus 9: no UEP qualifies) has no derivative: each
    parameter says why; eq. (39)'s minimum criterion is refused."""
    m = energyfn.build_model(energyfn.load_case("ieee9_mixed"))
    with pytest.warns(UserWarning):
        s = sensitivity(m, "bus9_fault", 0.05, ["gfm.D"])
    assert s.source == "boundary"
    assert all(s.d_V_cr[k] is None and "boundary" in s.not_differentiable[k]
               for k in s.params)
    assert all(np.isfinite(s.d_V_tc[k]) for k in s.params)
    with pytest.raises(energyfn.ParameterError, match="criteria"):
        sensitivity(m, "bus9_fault", 0.05, ["gfm.D"], criterion="min")
