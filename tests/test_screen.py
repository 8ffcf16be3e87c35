"""Batch assessment and contingency screening: assess_many vs per-point assess, resume after
an interruption, 1 vs 2 Dask workers, the V_cr cache."""

import importlib
import subprocess
import sys

import numpy as np
import pytest

import energyfn
from energyfn.workflows.batch import assess_many
from energyfn.workflows.screen import contingency_list, screen
from energyfn.verdict.status import Basis, basis_words


def test_assess_many_equals_per_point_assess(model1):
    tcs = [0.03, 0.06, 0.075, 0.09, 0.2]
    t = assess_many(model1, ["ug_sag", "bus4_fault"], tcs)
    assert len(t) == 10
    for row in t:
        a = energyfn.assess(model1, row["fault"], row["t_clear"])      # from scratch
        for k in ("V_tc", "V_max", "V_cr", "t_exit"):
            assert row[k] == pytest.approx(getattr(a, k), rel=1e-9, abs=1e-12), k
        assert (row["mu"] is None) == (a.mu is None)
        if a.mu is not None:
            assert row["mu"] == pytest.approx(a.mu, rel=1e-9, abs=1e-12)
        assert row["predicted"] == a.predicted and row["basis"] == a.basis
    df = t.to_pandas()
    assert list(df.columns)[:3] == ["fault", "t_clear", "criterion"] and len(df) == 10


def test_vcr_cache_is_keyed_by_parameters(model1, sep1):
    ce1 = energyfn.critical_energy(model1, sep1)
    assert energyfn.critical_energy(model1, sep1) is ce1            # same network, params
    m2 = model1.with_params({"gfm.P": [0.6, 0.6]})
    ce2 = energyfn.critical_energy(m2, energyfn.find_sep(m2))
    assert ce2 is not ce1 and abs(ce2.V_uep - ce1.V_uep) > 1e-3


def test_contingency_lists(case1):
    bus, notes = contingency_list(case1, "bus-faults")
    assert len(bus) == 11 and all(c.fault.bus != 1 for c in bus)
    assert {c.fault.bus for c in bus if c.fault.z_f != 0} == {2, 8}          # GFL buses
    # the ideal GFM sources hold buses 3 and 6: not assessable, listed apart, never ranked
    assert {c.fault.bus for c in bus}.isdisjoint({3, 6})
    assert sum("not assessable" in n for n in notes) == 2
    trips, skipped = contingency_list(case1, "line-trips")
    assert any("7-8" in s and "GFL2" in s for s in skipped)                 # radial: skipped
    assert all(c.fault.trip is not None for c in trips)
    named, _ = contingency_list(case1, "ug_sag,bus4_fault")
    assert [c.name for c in named] == ["ug_sag", "bus4_fault"]
    with pytest.raises(energyfn.ParameterError):
        contingency_list(case1, "nope")


def _strip(rows):
    return [{k: v for k, v in r.items() if not k.startswith("seconds")} for r in rows]


def test_interrupted_screen_resumes_to_the_same_result(case1, tmp_path):
    ref = screen(case1, "bus-faults", tmp_path / "ref", t_clear=0.07, confirm=1)
    with pytest.raises(KeyboardInterrupt):
        screen(case1, "bus-faults", tmp_path / "cut", t_clear=0.07, confirm=1, stop_after=4)
    with pytest.raises(energyfn.ParameterError, match="resume"):
        screen(case1, "bus-faults", tmp_path / "cut", t_clear=0.07, confirm=1)
    # the resume runs in a fresh process: nothing of this one's models, memos or V_cr
    code = ("import energyfn; from energyfn.workflows.screen import screen; "
            "c = energyfn.load_case('ieee14_mixed').variant('case1'); "
            f"r = screen(c, 'bus-faults', {str(tmp_path / 'cut')!r}, t_clear=0.07, confirm=1, "
            "resume=True); print(r.computed)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out[-1] == "7"                                       # only what was missing
    again = screen(case1, "bus-faults", tmp_path / "cut", t_clear=0.07, confirm=1, resume=True)
    assert again.computed == 0
    assert _strip(again.ranking.rows) == _strip(ref.ranking.rows)
    done = screen(case1, "bus-faults", tmp_path / "cut", t_clear=0.07, confirm=1, resume=True)
    assert done.computed == 0 and len(done.ranking) == 11
    import sqlite3

    n = sqlite3.connect(tmp_path / "cut" / "results.sqlite").execute(
        "SELECT COUNT(*) FROM results").fetchone()[0]
    assert n == 11                                              # no duplicate rows
    # least secure first: the rows not stable, then the stable ones, each by margin (an
    # uncertified row, no margin, stable by its reference run heads the stable ones); the
    # unstable ones were simulated
    inf = {"no exit": np.inf, "uncertified": -np.inf}
    rows = ref.ranking.rows
    stable = [r["predicted"] == "stable" for r in rows]
    assert stable == sorted(stable) and 0 < sum(stable) < len(rows)
    for group in (False, True):
        m = [r["margin"] if r["margin"] is not None else inf[r["margin_note"]]
             for r, s in zip(rows, stable) if s == group]
        assert all(a <= b for a, b in zip(m, m[1:]))
    for r in rows:
        if r["margin_note"] == "uncertified" and r["simulated"]:
            assert r["predicted"] == ("stable" if r["simulated"] == "returned_to_sep"
                                      else "unstable") and r["basis_code"] == "simulation"
    first = ref.ranking.rows[0]
    assert first["predicted"] == "unstable" and first["simulated"] == "pole_slip"
    assert (tmp_path / "ref" / "ranking.csv").read_text().count("\n") == 12


def test_one_and_two_dask_workers_give_identical_rankings(case1, tmp_path, monkeypatch):
    pytest.importorskip("dask.distributed")
    runner = importlib.import_module("energyfn.workflows.runner")   # where run looks them up
    real, calls = runner.run_dask, []

    def counted(*args):
        calls.append(len(args[1]))
        return real(*args)

    conts, _ = contingency_list(case1, "bus-faults")
    conts = conts[:6]
    a = screen(case1, conts, tmp_path / "w1", t_clear=0.07)
    monkeypatch.setattr(runner, "DASK_OVERHEAD", 0.0)     # force the cluster
    monkeypatch.setattr(runner, "run_dask", counted)
    b = screen(case1, conts, tmp_path / "w2", t_clear=0.07, workers=2)
    # the patches took effect: of each pass two run in process, the rest on the cluster
    # (the energy pass; then the reference runs of the rows the kappa rule did not decide)
    sims = sum(1 for r in a.ranking.rows if r["basis_code"] == "simulation")
    assert calls == [4] + ([sims - 2] if sims > 2 else [])
    assert _strip(a.ranking.rows) == _strip(b.ranking.rows)


def test_a_short_list_stays_in_process(case1, tmp_path, monkeypatch):
    """Six contingencies take well under the cluster's start-up: no processes are started."""
    runner = importlib.import_module("energyfn.workflows.runner")   # where run looks it up

    def no_cluster(*a, **k):
        raise AssertionError("a LocalCluster was started for a short list")

    monkeypatch.setattr(runner, "run_dask", no_cluster)
    with monkeypatch.context() as m:      # the patch is the object run calls: with no
        m.setattr(runner, "DASK_OVERHEAD", 0.0)           # overhead the cluster is asked for
        with pytest.raises(AssertionError, match="LocalCluster"):
            runner.run(lambda: 0, [()] * 4, 2, None, lambda t, r: None)
    conts, _ = contingency_list(case1, "bus-faults")
    r = screen(case1, conts[:6], tmp_path / "w", t_clear=0.07, workers=2)
    assert len(r.ranking) == 6


def test_a_seeded_sample_of_line_trips_is_a_deterministic_subset():
    from energyfn.workflows.screen import contingency_list

    case = energyfn.load_case("ieee39_inverters")
    full, _ = contingency_list(case, "line-trips")
    a, notes = contingency_list(case, "line-trips", sample=5, seed=3)
    b, _ = contingency_list(case, "line-trips", sample=5, seed=3)
    c, _ = contingency_list(case, "line-trips", sample=5, seed=4)
    names = [x.name for x in full]
    assert [x.name for x in a] == [x.name for x in b]            # the same seed, the same list
    assert [x.name for x in a] != [x.name for x in c]
    assert set(x.name for x in a) <= set(names)
    assert [x.name for x in a] == [n for n in names if n in {x.name for x in a}]   # in order
    assert len({x.fault.trip for x in a}) == 5 and any("sample of 5 lines" in n for n in notes)
    with pytest.raises(energyfn.ParameterError):
        contingency_list(case, "bus4_fault", sample=3)


def test_slow_tasks_go_to_the_cluster_one_by_one(monkeypatch):
    """A Dask task holds about CHUNK_SECONDS of work: fast contingencies are chunked by four,
    one that takes longer than that goes alone (results and the store do not wait)."""
    import time

    runner = importlib.import_module("energyfn.workflows.runner")   # where run looks them up
    seen = []
    monkeypatch.setattr(runner, "DASK_OVERHEAD", 0.0)
    monkeypatch.setattr(runner, "run_dask", lambda fn, tasks, w, s, on, chunk:
                        seen.append((len(tasks), chunk)))

    def task(dt):
        time.sleep(dt)
        return dt

    runner.run(task, [(0.0,)] * 10, 2, None, lambda t, r: None)
    runner.run(task, [(0.05,)] * 10, 2, None, lambda t, r: None)
    monkeypatch.setattr(runner, "CHUNK_SECONDS", 0.06)
    runner.run(task, [(0.05,)] * 10, 2, None, lambda t, r: None)
    assert seen == [(8, 4), (8, 4), (8, 1)]


def test_an_undecided_confirmation_says_why_in_the_ranking(case1, monkeypatch):
    """Energy certified, simulation undecided: the row's reason is the confirmation's own
    message (here a horizon too short to reach the proved ellipsoid)."""
    import energyfn.verdict.confirm as confirmation
    from energyfn.workflows.screen import screen_one

    cont = contingency_list(case1, "bus-faults")[0][0]
    ok = screen_one(case1, cont, 0.05, "pebs")
    assert ok["verdict"] == "stable" and ok["reason"] is None
    assert "proved neighbourhood" in ok["confirmation"]
    monkeypatch.setattr(confirmation, "default_horizon", lambda sc: 0.01)
    row = screen_one(case1, cont, 0.05, "pebs")
    assert row["certified"] and row["energy_verdict"] == "stable"
    assert row["verdict"] == "uncertified"
    assert row["reason"] == "post-fault simulation: no decision within 0.01 s after clearing"


def _independent_excursion(case1, name, t_clear, t_end=5.0):
    """Largest angle excursion (degrees) from the post-fault SEP of an independent run: the
    NumPy right-hand side of the Kron-reduced fault-on and post-fault networks, scipy LSODA,
    1 ms samples."""
    from scipy.integrate import solve_ivp

    from energyfn.model.reference import numpy_rhs
    from energyfn.network.reduction import post_fault_fault, reduce
    from energyfn.simulation.scenario import scenario

    model = energyfn.build_model(case1)
    fault = next(c for c in contingency_list(case1, "line-trips")[0] if c.name == name).fault
    sc = scenario(model, fault)
    ob, iref, N = model.omega_b, sc.sep_pre.iref, model.N
    f_on = numpy_rhs(reduce(case1, fault), sc.p_fault, iref, ob)
    f_post = numpy_rhs(reduce(case1, post_fault_fault(fault)), sc.p_post, iref, ob)
    kw = dict(method="LSODA", rtol=1e-10, atol=1e-12)
    a = solve_ivp(f_on, (0, t_clear), sc.sep_pre.x, **kw)
    b = solve_ivp(f_post, (t_clear, t_end), a.y[:, -1],
                  t_eval=np.arange(t_clear, t_end, 1e-3), **kw)
    return np.degrees(np.abs(b.y[:N].T - sc.sep_post.delta).max())


def test_a_screen_by_simulation_ranks_by_angle_excursion(case1, tmp_path):
    """`method="simulation"`: every contingency simulated. Where the energy screen proved a
    contingency stable (a certified post-fault run), the simulation calls it stable too.
    The ranking is checked by its properties, not by the margin's formula: every slipped
    contingency ranks below every stable one, and of two stable ones the one with the larger
    angle excursion never ranks as more secure. The excursions it ranks by are those of
    independent runs (`_independent_excursion`): of a proved contingency and of the least
    secure stable one to 0.05 degrees, and the most secure slipped one slips there too."""
    sim = screen(case1, "line-trips", tmp_path / "sim", t_clear=0.07, method="simulation")
    en = screen(case1, "line-trips", tmp_path / "en", t_clear=0.07, prove=True)
    assert sim.method == "simulation" and sim.energy_function is None
    ranked = sim.ranking.rows                                   # least secure first
    rows = {r["contingency"]: r for r in ranked}
    proved = [r["contingency"] for r in en.ranking.rows
              if r["predicted"] == "stable" and
              r["basis"] == basis_words(Basis.certified_simulation)]
    assert len(proved) >= 10 and all(rows[c]["predicted"] == "stable" for c in proved)
    for r in ranked:
        assert (r["predicted"] == "unstable") == (r["simulated"] == "pole_slip")
    slipped = [k for k, r in enumerate(ranked) if r["predicted"] == "unstable"]
    stable = [k for k, r in enumerate(ranked) if r["predicted"] == "stable"]
    assert slipped and stable and len(slipped) + len(stable) == len(ranked)
    assert max(slipped) < min(stable)                   # a slip ranks below every stable one
    d = [ranked[k]["max_angle_deg"] for k in stable]
    assert all(x >= y for x, y in zip(d, d[1:]))        # larger excursion: never more secure
    assert all(ranked[k]["margin"] <= 0 for k in slipped)
    assert all(ranked[k]["margin"] > 0 for k in stable)
    for name in (proved[0], ranked[min(stable)]["contingency"]):
        d_ref = _independent_excursion(case1, name, 0.07)
        assert abs(rows[name]["max_angle_deg"] - d_ref) < 0.05, (rows[name], d_ref)  # degrees
    assert _independent_excursion(case1, ranked[max(slipped)]["contingency"], 0.07) > 360


def test_a_screen_by_simulation_is_its_own_store(case1, tmp_path):
    """A store holds one method: an energy screen's store is not resumed by simulation; a
    screen by simulation takes no --confirm and resumes to the same ranking."""
    conts, _ = contingency_list(case1, "line-trips")
    conts = conts[:5]
    screen(case1, conts, tmp_path / "en", t_clear=0.07)
    with pytest.raises(energyfn.ParameterError, match="other inputs"):
        screen(case1, conts, tmp_path / "en", t_clear=0.07, method="simulation", resume=True)
    with pytest.raises(energyfn.ParameterError, match="--confirm"):
        screen(case1, conts, tmp_path / "x", t_clear=0.07, method="simulation", confirm=2)
    with pytest.raises(energyfn.ParameterError, match="--method"):
        screen(case1, conts, tmp_path / "y", t_clear=0.07, method="simulated")
    a = screen(case1, conts, tmp_path / "s", method="simulation")
    b = screen(case1, conts, tmp_path / "s", method="simulation", resume=True)
    assert b.computed == 0 and _strip(a.ranking.rows) == _strip(b.ranking.rows)
    assert all(r["cct_simulation"] is None or r["margin"] == r["cct_simulation"]
               for r in a.ranking.rows)


def test_a_cct_row_with_no_exit_ranks_by_its_confirmed_cct():
    """CCT mode: a row whose fault-on trajectory never exits up to t_max ranks by the CCT its
    confirmation gave (t_max, or lower where the run at t_max was not confirmed), not as
    infinitely secure; none confirmed ranks as undecided, first for --confirm."""
    from energyfn.workflows.screen import _margin

    row = {"certified": True, "cct_energy": None, "exit_reason": "none"}
    assert _margin({**row, "cct_confirmed": 2.0}, None) == 2.0
    assert _margin({**row, "cct_confirmed": 1.25}, None) == 1.25
    assert _margin({**row, "cct_confirmed": None}, None) == -np.inf
    assert _margin({**row, "cct_energy": 0.2, "cct_confirmed": 0.19}, None) == 0.19
    assert _margin({**row, "certified": False, "cct_confirmed": 2.0}, None) == -np.inf


def _reference(case, name, tc):
    """The reference run of one contingency at tc, independently of the screen."""
    from energyfn.simulation.scenario import scenario
    from energyfn.simulation.simulate import Simulator
    from energyfn.verdict.cct import reference_run
    from energyfn.verdict.status import outcome_verdict

    model = energyfn.build_model(case)
    conts = {c.name: c for c in contingency_list(case, "bus-faults")[0]}
    return outcome_verdict(reference_run(Simulator(model, "auto"), scenario(
        model, conts[name].fault), tc).outcome)


def test_the_kappa_rule_screens_above_kappa_and_simulates_the_rest(case1, tmp_path):
    """At --tc with the calibrated criterion: a row is stable without a simulation only
    where its energy margin is at least kappa (basis screened); every other row has its
    reference run, whose outcome is its verdict; the rows per basis add up. Each screened
    row's verdict is checked by its own reference run here."""
    from energyfn.conventions import SCREEN_KAPPA

    kappa = SCREEN_KAPPA[("tef", "pebs-cuep")]
    r = screen(case1, "bus-faults", tmp_path / "k", t_clear=0.07, criterion="pebs-cuep")
    assert r.kappa == kappa
    rows = r.ranking.rows
    assert sum(r.by_basis.values()) == len(rows)
    screened = [x for x in rows if x["basis_code"] == Basis.screened]
    assert screened and r.by_basis["screened"] == len(screened)
    for x in rows:
        if x["basis_code"] == Basis.screened:
            assert x["energy_verdict"] == "stable" and x["simulated"] is None
            assert x["margin"] is None or x["margin"] >= kappa
            assert _reference(case1, x["contingency"], 0.07) == "stable"
        else:
            assert x["simulated"] is not None, x
            assert x["basis_code"] == Basis.simulation
            assert x["predicted"] == ("stable" if x["simulated"] == "returned_to_sep"
                                      else "unstable"), x
            assert x["margin"] is None or x["energy_verdict"] != "stable" or \
                x["margin"] < kappa


def test_prove_confirms_every_energy_stable_row(case1, tmp_path):
    """--prove: no row is screened; every energy-stable row rests on a certified
    post-fault run (or says why not), as assess confirms."""
    r = screen(case1, "bus-faults", tmp_path / "p", t_clear=0.07, criterion="pebs-cuep",
               prove=True)
    assert r.kappa is None and "screened" not in r.by_basis
    for x in r.ranking.rows:
        if x["energy_verdict"] == "stable":
            assert x["basis_code"] in (Basis.certified_simulation, Basis.simulation_slip,
                                       Basis.simulation_undecided), x


def test_kappa_is_not_applied_where_it_was_not_calibrated(case1, tmp_path):
    """A criterion kappa was not calibrated for: every energy-stable row is proved, and
    the screen says so."""
    r = screen(case1, "bus-faults", tmp_path / "u", t_clear=0.07, criterion="uep")
    assert r.kappa is None and "screened" not in r.by_basis
    assert any("kappa is calibrated" in m for m in r.skipped)


def test_every_cct_row_says_its_basis(case1, tmp_path):
    """--cct: a row whose CCT is confirmed rests on a certified run (basis proved), and that
    CCT is not above the independently searched simulated CCT of the confirmed rows."""
    r = screen(case1, "bus4,bus7,fault2_trip2-3,fault4_trip4-5", tmp_path / "c", confirm=4)
    assert sum(r.by_basis.values()) == len(r.ranking.rows) == 4
    for x in r.ranking.rows:
        proved = x["cct_confirmed"] is not None
        assert x["basis_code"] == (Basis.certified_simulation if proved else Basis.energy)
        if proved and x["cct_simulation"] is not None:
            assert x["cct_confirmed"] <= x["cct_simulation"] + 1e-3, x
