"""Every cache is keyed on what its value depends on: change one input, get a new value
(issue: correctness). The certificate's own cache test is in test_certificate.py."""

from dataclasses import replace

import numpy as np
import pytest

import energyfn
from energyfn.analysis.critical import CACHE_SIZE, critical_energy
from energyfn.workflows.screen import case_key
from energyfn.design.sensitivity import assessment_graph
from energyfn.simulation.options import SimOptions
from energyfn.simulation.scenario import scenario
from energyfn.simulation.simulate import Simulator


def _heavier(case, k=1.1):
    """The same case with every load scaled by k (same devices: with_case applies)."""
    net = case.network
    return replace(case, network=replace(net, Pd=net.Pd * k, Qd=net.Qd * k))


def test_assessment_graph_is_per_network(model1):
    """A with_case copy shares the memo; its graph must hold its own fault-on network."""
    m2 = model1.with_case(_heavier(model1.case))
    f = model1.case.faults["bus4_fault"]
    g1, g2 = assessment_graph(model1, f), assessment_graph(m2, f)
    assert g1 is not g2
    assert not np.allclose(g1.net_fault, g2.net_fault)
    assert np.allclose(g2.net_fault, m2.network_vector(f))
    assert assessment_graph(model1, f) is g1


def test_network_dae_is_per_network(model1):
    """The full-network DAE of a with_case copy simulates that copy's network: its SEP
    (the reduced model's, independent) is an equilibrium of it."""
    m2 = model1.with_case(_heavier(model1.case, 1.05))
    o = SimOptions(stop_on_settle=False)
    Simulator(model1, "network", options=o)              # fills the shared memo first
    sim2 = Simulator(m2, "network", options=o)
    sc = scenario(m2, energyfn.SlackVoltageSag(1.0))      # no disturbance at all
    tr = sim2.run(sc, 0.0, 2.0, with_energy=False)
    assert np.max(np.abs(tr.x[-1] - sc.sep_pre.x)) < 1e-6


def test_critical_energy_cache_is_keyed_and_bounded(model1, sep1):
    c0 = critical_energy(model1, sep1, boundary=False)
    assert critical_energy(model1, sep1, boundary=False) is c0
    m2 = model1.with_params({"gfm.P": [0.45, 0.55]})
    c2 = critical_energy(m2, energyfn.find_sep(m2), boundary=False)
    assert c2 is not c0 and c2.value != pytest.approx(c0.value)
    assert len(model1.memo["critical_energy"]) <= CACHE_SIZE


def test_worker_model_key_sees_every_input(case1):
    k = case_key(case1)
    assert case_key(case1) == k
    moved = replace(case1, gfm=(replace(case1.gfm[0], bus=case1.gfm[0].bus + 1),
                                *case1.gfm[1:]))
    slack = replace(case1, slack=replace(case1.slack, bus=2))
    net = case1.network
    rewired = replace(case1, network=replace(net, t_bus=net.t_bus[::-1].copy()))
    keys = {case_key(c) for c in (moved, slack, rewired, _heavier(case1))}
    assert k not in keys and len(keys) == 4


def test_critical_energy_of_another_sep_is_refused(model1, sep1):
    """A fault-and-trip has its own post-fault SEP: the pre-fault candidates are refused."""
    from energyfn.analysis.energy import energy_function
    from energyfn.verdict.analysis import analyse_fault

    f = energyfn.BusFault(4, trip=(4, 5), name="t")
    sc = scenario(model1, f, sep1)
    ce = critical_energy(model1, sep1, boundary=False)
    with pytest.raises(energyfn.ParameterError, match="another SEP"):
        analyse_fault(Simulator(model1), sc, energy_function(model1, sc.sep_post), "uep",
                      critical=ce)


def test_failed_basin_test_is_a_status_not_an_exit(model1, monkeypatch):
    """A reduced-flow integration that fails is neither 'returns' nor 'leaves': the exit
    point search stops with status integration_failed, and pebs falls back with the reason."""
    from energyfn.verdict import exitpoint
    from energyfn.analysis.energy import energy_function
    from energyfn.errors import Status
    from energyfn.verdict.analysis import analyse_fault

    sim = Simulator(model1)
    sc = scenario(model1, "ug_sag")
    E = energy_function(model1, sc.sep_post)
    F, rn, F1 = exitpoint._angle_flow(model1)

    def broken(*a, **k):
        raise RuntimeError("CVODES: too much work")

    monkeypatch.setitem(model1.memo, "angle_flow", (F, rn, broken))
    fa = analyse_fault(sim, sc, E, "pebs")
    assert fa.cuep.status is Status.integration_failed
    assert any("failed to integrate" in m for m in fa.messages) and fa.source == "uep"


def test_uncertified_boundary_minimum_is_never_a_v_cr(model1, sep1, monkeypatch):
    """dOmega with no certified IPOPT optimum is an upper bound of the minimum: criterion
    min (eq. 39) is then uncertified instead of optimistic."""
    from energyfn.analysis import critical
    from energyfn.errors import Status

    real = critical.boundary_minimum

    def no_optimum(model, sep, E, *a, **k):
        bm = real(model, sep, E, *a, **k)
        return replace(bm, solved=0)

    monkeypatch.setattr(critical, "boundary_minimum", no_optimum)
    model1.memo.pop("critical_energy", None)
    ce = critical.critical_energy(model1, sep1, "min")
    assert ce.boundary.status is Status.not_converged and ce.value is None
    assert any("upper bound" in m for m in ce.messages)
    model1.memo.pop("critical_energy", None)
