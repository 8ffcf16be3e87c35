"""The pebs-cuep criterion (issue 39): V_cr is the smaller of the exit point's potential
energy and the controlling UEP's energy where both exist, the one that exists otherwise.
Every expected value comes from separate runs of the existing criteria pebs and cuep."""

import json

import pytest
from typer.testing import CliRunner

import energyfn
from energyfn.analysis.energy import energy_function
from energyfn.cli.app import app
from energyfn.conventions import CRITERIA, DEFAULT_CRITERION
from energyfn.simulation.scenario import scenario
from energyfn.simulation.simulate import Simulator
from energyfn.verdict.analysis import analyse_fault


@pytest.fixture(scope="module")
def grids():
    out = {}
    for name, variant in (("ieee14_mixed", "case1"), ("ieee39_mixed", None)):
        c = energyfn.load_case(name)
        model = energyfn.build_model(c.variant(variant) if variant else c)
        out[name] = (model, Simulator(model))
    return out


def _three(grids, grid, fault):
    model, sim = grids[grid]
    sc = scenario(model, fault)
    E = energy_function(model, sc.sep_post, kind="tef")
    return {c: analyse_fault(sim, sc, E, c) for c in ("pebs", "cuep", "pebs-cuep")}


# both own candidates found; on some the controlling UEP is the lower, on others the exit
# point (which one is not assumed: it is read off the separate runs)
BOTH = [("ieee14_mixed", "ug_sag"), ("ieee14_mixed", "bus4_fault"),
        ("ieee14_mixed", "fault2_trip2-3"), ("ieee39_mixed", "bus16_fault"),
        ("ieee39_mixed", "fault1_trip1-39"), ("ieee39_mixed", "bus8")]


@pytest.mark.parametrize("grid,fault", BOTH)
def test_v_cr_is_the_smaller_of_pebs_and_cuep(grids, grid, fault):
    fa = _three(grids, grid, fault)
    p, c, pc = fa["pebs"], fa["cuep"], fa["pebs-cuep"]
    assert p.source == "pebs" and c.source == "cuep"        # both the fault's own here
    assert pc.V_cr == min(p.V_cr, c.V_cr)
    lower = "pebs" if p.V_cr <= c.V_cr else "cuep"
    assert pc.source == lower
    # a lower level is left no later: the energy CCT at most both, and that of the
    # criterion whose level it took (Omega at the state for both, C10)
    assert p.cct_energy is not None and c.cct_energy is not None
    assert pc.cct_energy <= min(p.cct_energy, c.cct_energy) + 1e-12
    assert pc.cct_energy == pytest.approx(fa[lower].cct_energy, abs=1e-9)
    assert pc.exit.reason == fa[lower].exit.reason
    assert pc.certified and pc.reason is None


def test_without_a_controlling_uep_v_cr_is_the_exit_points(grids):
    """ieee39_mixed fault9_trip8-9: Newton finds no controlling UEP (cuep falls back to the
    closest UEP); pebs-cuep keeps the exit point's energy, as pebs, and says so."""
    fa = _three(grids, "ieee39_mixed", "fault9_trip8-9")
    p, c, pc = fa["pebs"], fa["cuep"], fa["pebs-cuep"]
    assert c.source in ("uep", "boundary") and p.source == "pebs"
    assert (pc.V_cr, pc.source) == (p.V_cr, "pebs")
    assert pc.cct_energy == pytest.approx(p.cct_energy, abs=1e-9)
    assert any("no controlling UEP" in m and "exit point's" in m for m in pc.messages)


def test_with_neither_it_falls_back_to_the_closest_uep_as_pebs_does(grids):
    """ieee14_mixed bus9: no exit point (hence no controlling UEP) within the horizon; all
    three fall back to the closest-UEP candidate, fault-independent (Omega not at the
    state), and no exit is found."""
    fa = _three(grids, "ieee14_mixed", "bus9")
    p, pc = fa["pebs"], fa["pebs-cuep"]
    assert p.source == "uep" and fa["cuep"].source == "uep"
    assert (pc.V_cr, pc.source) == (p.V_cr, "uep")
    assert pc.cct_energy == p.cct_energy and pc.exit.reason == p.exit.reason
    assert any("falls back to the closest-UEP candidate" in m for m in pc.messages)


def test_the_criterion_is_the_default():
    assert "pebs-cuep" in CRITERIA and DEFAULT_CRITERION == "pebs-cuep"
    r = CliRunner().invoke(app, ["assess", "ieee14_mixed", "--variant", "case1", "--fault",
                                 "ug_sag", "--tc", "0.05",
                                 "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    model = energyfn.build_model(energyfn.load_case("ieee14_mixed", "case1"))
    sim = Simulator(model)
    sc = scenario(model, "ug_sag")
    E = energy_function(model, sc.sep_post, kind="tef")
    want = min(analyse_fault(sim, sc, E, c).V_cr for c in ("pebs", "cuep"))
    assert d["criterion"] == "pebs-cuep" and d["V_cr"] == pytest.approx(want, rel=1e-12)
    assert d["V_cr_source"] in ("pebs", "cuep")


@pytest.mark.parametrize("grid,fault", BOTH)
def test_a_proof_is_tried_up_to_the_exit_points_level(grids, grid, fault):
    """Where pebs-cuep took the CUEP's lower level, a confirmation is still tried up to
    the exit of the exit point's level: that exit is pebs's own (a separate pebs run), so
    the confirmed verdict and the confirmed CCT do not lose what pebs would prove."""
    fa = _three(grids, grid, fault)
    p, pc = fa["pebs"], fa["pebs-cuep"]
    assert pc.widest_exit.t == pytest.approx(p.exit.t, abs=1e-9)
    assert pc.widest_exit.reason == p.exit.reason
    if pc.source == "pebs":
        assert pc.proof_exit is None
    else:
        assert pc.proof_exit is not None and pc.exit.t <= pc.proof_exit.t
    # between the two exits: not proved stable by energy, yet a run is tried
    if pc.exit.t < p.exit.t - 2e-3:
        tc = 0.5 * (pc.exit.t + p.exit.t)
        assert pc.predicted(tc) == "not_proved_stable" and p.predicted(tc) == "stable"
        assert pc.worth_confirming(tc) and p.worth_confirming(tc)
    tc = p.exit.t + 1e-3
    assert not pc.worth_confirming(tc) and not p.worth_confirming(tc)


def test_assess_confirms_between_the_two_exits():
    """ieee39_mixed bus16_fault (CUEP level below the exit point's): at a t_c between the
    two exits, assess(confirm_mode="auto") with pebs-cuep runs the confirmation, and its
    verdict equals pebs's confirmed verdict; with confirm "never" it is not proved stable."""
    model = energyfn.build_model(energyfn.load_case("ieee39_mixed"))
    sim = Simulator(model)
    sc = scenario(model, "bus16_fault")
    E = energy_function(model, sc.sep_post, kind="tef")
    p, pc = (analyse_fault(sim, sc, E, c) for c in ("pebs", "pebs-cuep"))
    if not pc.exit.t < p.exit.t - 2e-3:
        pytest.skip("the two exits coincide on this fault")
    tc = 0.5 * (pc.exit.t + p.exit.t)
    a = energyfn.assess(model, "bus16_fault", tc, simulator=sim, analysis=pc)
    b = energyfn.assess(model, "bus16_fault", tc, simulator=sim, analysis=p)
    assert a.energy_verdict == "not_proved_stable" and b.energy_verdict == "stable"
    assert a.confirmation is not None and (a.predicted, a.basis) == (b.predicted, b.basis)
    n = energyfn.assess(model, "bus16_fault", tc, simulator=sim, analysis=pc,
                        confirm_mode="never")
    assert n.predicted == "not_proved_stable" and n.confirmation is None


def test_without_the_fallback_a_fault_with_no_level_of_its_own_is_uncertified(grids):
    """The screen's kappa rule (C25) skips the closest-UEP search: where neither an exit
    point nor a controlling UEP exists (ieee14 bus10: the sustained fault never leaves the
    reduced flow's basin), ``fallback=False`` leaves the analysis uncertified with the
    reason, on the same fault-on trajectory; the fallback itself gives the closest UEP's
    level, as ``critical_energy`` finds it on its own; a given CriticalEnergy is used."""
    from energyfn.analysis.critical import critical_energy

    model, sim = grids["ieee14_mixed"]
    sc = scenario(model, "bus10")
    E = energy_function(model, sc.sep_post, kind="tef")
    full = analyse_fault(sim, sc, E, "pebs-cuep")
    cut = analyse_fault(sim, sc, E, "pebs-cuep", fallback=False)
    ce = critical_energy(model, sc.sep_post, "uep", energy=E)
    assert full.source == "uep" and full.V_cr == pytest.approx(ce.value, rel=1e-12)
    assert cut.V_cr is None and not cut.certified and cut.critical is None
    assert "closest-UEP" in cut.reason and "no exit point" in cut.reason
    assert cut.fault_on.t[-1] == pytest.approx(full.fault_on.t[-1])
    given = analyse_fault(sim, sc, E, "pebs-cuep", fallback=False, critical=ce)
    assert given.V_cr == full.V_cr and given.source == "uep"
    # a fault with a level of its own is untouched by the switch
    sc2 = scenario(model, "bus4_fault")
    E2 = energy_function(model, sc2.sep_post, kind="tef")
    a, b = (analyse_fault(sim, sc2, E2, "pebs-cuep", fallback=f) for f in (True, False))
    assert (a.V_cr, a.source, a.cct_energy) == (b.V_cr, b.source, b.cct_energy)
