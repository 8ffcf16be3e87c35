"""No infinite bus (``[slack] kind = "machine"``, docs/method.md C19): the slack's generator
is a classical machine and the angles are measured from the centre of inertia. Checked
against an independent classical-machine simulation in absolute angles (pypower's power
flow and Y-bus, E' behind x'_d, constant-impedance loads, its own Kron reduction, scipy),
the SEP against that power flow, and the structure (no structural zero eigenvalue left,
the centre of inertia conserved, the paper's V refused with a reason, not a wrong answer)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import energyfn
from energyfn.errors import EnergyfnError
from energyfn.network.machines import case_toml
from energyfn.simulation.options import SimOptions
from energyfn.simulation.scenario import scenario
from energyfn.simulation.simulate import Simulator
from helpers import MODELS


@pytest.fixture(scope="module")
def case39m(tmp_path_factory):
    d = tmp_path_factory.mktemp("c39m")
    p = d / "c39m.toml"
    p.write_text(case_toml(str(MODELS / "case39.m"), slack_kind="machine"))
    return energyfn.load_case(p)


def pypower_classical(case, fault_bus, t_c, t_end, times, z_f: complex = 0j,
                      method: str = "DOP853", trip: tuple[int, int] | None = None):
    """Absolute machine angles (rad) at ``times`` (after t_c), the inertias and the
    pre-fault angles, of the classical model built from pypower:
    power flow with every generator PV at its dispatch (bus 31 the reference), E' = V + j x'_d
    I_g, loads as impedances at the solved voltages, Kron reduction to the internal nodes,
    swing equations 2H S_n/S_b * w' = P_m - P_e - D w, delta' = w_b w. ``trip``: the branch
    (from, to) taken out at clearing (a fault-and-trip)."""
    from pypower.api import case39, ext2int, ppoption, runpf
    from pypower.idx_brch import BR_STATUS
    from pypower.idx_bus import PD, QD, VA, VM
    from pypower.idx_gen import GEN_BUS, PG, QG
    from pypower.makeYbus import makeYbus

    ppc = case39()
    r, ok = runpf(ppc, ppoption(VERBOSE=0, OUT_ALL=0))
    assert ok
    r = ext2int(r)                          # (case39's buses 1..39 become 0..38)
    Sb = r["baseMVA"]
    bus, gen, branch = r["bus"], r["gen"], r["branch"]
    from pypower.idx_brch import F_BUS, T_BUS

    V = bus[:, VM] * np.exp(1j * np.deg2rad(bus[:, VA]))
    load = np.diag((bus[:, PD] - 1j * bus[:, QD]) / Sb / np.abs(V) ** 2)
    on = branch[:, BR_STATUS] > 0
    Y = makeYbus(Sb, bus, branch[on])[0].toarray() + load
    if trip is not None:
        ends = {trip[0] - 1, trip[1] - 1}         # (internal numbering: bus - 1)
        cut = np.array([{int(f), int(t)} == ends for f, t in branch[:, [F_BUS, T_BUS]]])
        assert cut.sum() == 1
        Y_post = makeYbus(Sb, bus, branch[on & ~cut])[0].toarray() + load
    nb = Y.shape[0]
    # the machines, in the order energyfn lists them (generator order), parameters as inputs
    mach = [g for g in case.gfm if g.kind == "machine"]
    gb = [int(b) for b in gen[:, GEN_BUS]]
    assert [m.terminal - 1 for m in mach] == gb
    xd = np.array([m.xd_p * Sb / m.mbase for m in mach])
    J = np.array([m.J for m in mach])
    D = np.array([m.D for m in mach])
    Sg = (gen[:, PG] + 1j * gen[:, QG]) / Sb
    E = V[gb] + 1j * xd * np.conj(Sg / V[gb])
    ng = len(mach)

    def extended(Yn):
        Yx = np.zeros((nb + ng, nb + ng), dtype=complex)
        Yx[:nb, :nb] = Yn
        for k, b in enumerate(gb):
            y = 1 / (1j * xd[k])
            Yx[nb + k, nb + k] += y
            Yx[b, b] += y
            Yx[nb + k, b] -= y
            Yx[b, nb + k] -= y
        return Yx

    def reduced(fault, Yn=Y):
        Yk = extended(Yn)
        ground = fault if z_f == 0 else None
        if fault is not None and z_f != 0:
            Yk[fault, fault] += 1 / z_f                 # a fault through z_f
        keep = [i for i in range(nb) if i != ground]
        a = np.arange(nb, nb + ng)
        Ybb = Yk[np.ix_(keep, keep)]
        return Yk[np.ix_(a, a)] - Yk[np.ix_(a, keep)] @ np.linalg.solve(Ybb, Yk[np.ix_(keep, a)])

    Yf, Yp = reduced(fault_bus - 1), reduced(None)
    Pm = (E * np.conj(Yp @ E)).real               # the pre-fault electrical power
    if trip is not None:
        Yp = reduced(None, Y_post)
    Emag = np.abs(E)
    wb = case.base.omega_b

    def rhs(Yr):
        def f(t, y):
            d, w = y[:ng], y[ng:]
            e = Emag * np.exp(1j * d)
            Pe = (e * np.conj(Yr @ e)).real
            return np.concatenate([wb * w, (Pm - Pe - D * w) / J])
        return f

    y0 = np.concatenate([np.angle(E), np.zeros(ng)])
    kw = dict(method=method, rtol=1e-11, atol=1e-12)
    a = solve_ivp(rhs(Yf), (0, t_c), y0, **kw)
    b = solve_ivp(rhs(Yp), (t_c, t_end), a.y[:, -1], dense_output=True, **kw)
    if not (a.success and b.success):            # (sol would extrapolate past a failure)
        raise RuntimeError(f"scipy {method} failed: {a.message} / {b.message}")
    return b.sol(times)[:ng].T, J, y0[:ng]


@pytest.mark.parametrize("undamped", [False, True], ids=["D=1", "D=0"])
def test_trajectory_equals_an_independent_absolute_angle_simulation(case39m, undamped):
    """D = 1: the frequency settles; D = 0 (PSS/E data): it never does, the angles from the
    centre of inertia still agree."""
    if undamped:
        case39m = case39m.with_params({"sg.D": 0.0})
    model = energyfn.build_model(case39m)
    sc = scenario(model, "bus16")
    sim = Simulator(model, options=SimOptions(rtol=1e-10, atol=1e-11))
    tr = sim.run(sc, 0.2, 5.0)
    keep = (tr.t > 0.2 + 1e-9)
    t = tr.t[keep]
    d_ref, J, _ = pypower_classical(case39m, 16, 0.2, 5.0, t)
    coi = d_ref @ J / J.sum()
    ours = tr.x[keep][:, model.sl_dM]
    err = np.max(np.abs((d_ref - coi[:, None]) - ours))
    swing = np.max(np.abs(ours - ours[0]))
    assert swing > 0.3                        # a real swing, not a trivial agreement
    print(f"max |COI angle difference| {err:.2e} rad over a swing of {swing:.3f} rad")
    assert err < 1e-6, err


def test_a_fault_and_trip_equals_the_independent_simulation(case39m):
    """Fault at bus 16 cleared by tripping line 16-17: the post-fault network of the
    independent pypower simulation is rebuilt without that branch."""
    model = energyfn.build_model(case39m)
    sc = scenario(model, "fault16_trip16-17")
    sim = Simulator(model, options=SimOptions(rtol=1e-10, atol=1e-11))
    tr = sim.run(sc, 0.15, 5.0)
    keep = (tr.t > 0.15 + 1e-9)
    d_ref, J, _ = pypower_classical(case39m, 16, 0.15, 5.0, tr.t[keep], trip=(16, 17))
    ours = tr.x[keep][:, model.sl_dM]
    err = np.max(np.abs((d_ref - (d_ref @ J / J.sum())[:, None]) - ours))
    no_trip = pypower_classical(case39m, 16, 0.15, 5.0, tr.t[keep])[0]
    moved = np.max(np.abs((no_trip - (no_trip @ J / J.sum())[:, None]) - ours))
    assert moved > 1e-2 and err < 1e-6, (err, moved)   # the trip matters, and agrees


def test_sep_is_the_power_flow_in_the_coi_frame(case39m):
    model = energyfn.build_model(case39m)
    sep = energyfn.find_sep(model)
    J = sep.p[model.param_index("gfm.J")]
    d = sep.delta[model.sl_dM]
    assert abs(d @ J) < 1e-12                       # centre of inertia at 0
    init = np.asarray(case39m.init_delta)
    shift = init - d
    assert np.ptp(shift) < 1e-9                     # the power-flow angles, turned
    assert np.max(np.abs(sep.x[model.N:])) < 1e-9   # balanced: w_s = 0 before the fault
    # the structural zero (a common turn of all angles) is not among the eigenvalues
    assert sep.stable and sep.eigenvalues.size == model.nx - 1


def test_a_trip_settles_at_an_off_nominal_frequency(case39m):
    """After a line trip the losses change and no governor restores the frequency: the SEP
    has a common w_s != 0, with sum(P_m - P_e) = sum(D) w_s."""
    model = energyfn.build_model(case39m)
    sc = scenario(model, "fault16_trip16-17")
    ws = sc.sep_post.x[model.N:]
    assert np.ptp(ws) < 1e-12 and abs(ws[0]) > 1e-6
    P = model.outputs(sc.sep_post.x, sc.p_post, sc.sep_post.iref, sc.net_post)[3]
    D = sc.p_post[model.param_index("gfm.D")]
    Pm = sc.p_post[model.param_index("gfm.P")]
    assert abs(np.sum(Pm - np.asarray(P).ravel()) - D.sum() * ws[0]) < 1e-10


def test_undamped_grid_has_a_relative_equilibrium_after_a_trip(case39m):
    """Every D = 0 and a trip: no equilibrium, but a relative one (the angles fixed in the
    centre-of-inertia frame, every machine accelerating alike: P_m - P_e = J a)."""
    model = energyfn.build_model(case39m.with_params({"sg.D": 0.0}))
    sc = scenario(model, "fault16_trip16-17")
    x = sc.sep_post.x
    xdot = model.eval_f(x, sc.p_post, sc.sep_post.iref, sc.net_post)
    assert np.max(np.abs(xdot[:model.N])) < 1e-10           # the angles stand still
    acc = xdot[model.N:]
    assert np.ptp(acc) < 1e-10 and abs(acc[0]) > 1e-6        # a common acceleration
    assert sc.sep_post.marginal                               # undamped: simulation decides


def test_paper_v_is_refused_and_the_dae_agrees(case39m):
    """The paper's V is written against the infinite bus: refused, naming what works (the
    tef, C23, whose verdicts are tested in test_coi_energy.py); the full-network DAE in the
    centre-of-inertia frame gives the reduced ODE's trajectory."""
    with pytest.raises(EnergyfnError, match="no infinite bus.*--energy tef"):
        energyfn.assess(case39m, "bus16", 0.1, energy="paper")
    # the full-network DAE takes the centre-of-inertia frame too: the same trajectory
    model = energyfn.build_model(case39m)
    sc = scenario(model, "fault16_trip16-17")
    a = Simulator(model, "reduced").run(sc, 0.15, 2.0, with_energy=False)
    b = Simulator(model, "network").run(sc, 0.15, 2.0, with_energy=False)
    tt = np.linspace(0.2, 2.0, 10)
    for k in range(model.nx):
        assert np.max(np.abs(np.interp(tt, a.t, a.x[:, k]) - np.interp(tt, b.t, b.x[:, k]))) \
            < 1e-6
    r = energyfn.critical_clearing_time(energyfn.build_model(case39m), "bus16",
                                        method="simulation", tol=1e-3)
    assert 0.3 < r.cct_simulation < 0.7


def test_slack_kind_is_checked_in_the_case_file(tmp_path):
    from energyfn.errors import CaseError

    text = case_toml(str(MODELS / "case39.m"), slack_kind="machine")
    p = tmp_path / "a.toml"
    p.write_text(text.replace('kind = "machine"', 'kind = "generator"'))
    with pytest.raises(CaseError, match="slack.kind") as e:
        energyfn.load_case(p)
    assert "generator" in str(e.value)
    p.write_text(text.replace("[machines]", "[unused]").split("[unused]")[0])
    with pytest.raises(CaseError, match="needs the \\[machines\\] table"):
        energyfn.load_case(p)


def test_a_trip_settles_at_its_own_frequency_and_energy_steps_are_refused(case39m, tmp_path):
    """After a trip the run settles at w_s != 0: 'returned_to_sep' (not stretched to the
    longest horizon by |w| > 0); sensitivity and the screen with the paper's V refuse with the
    reason, no traceback; simulate --plot and --out work without an energy function."""
    from typer.testing import CliRunner

    from energyfn.cli.app import app

    model = energyfn.build_model(case39m)
    sc = scenario(model, "fault16_trip16-17")
    tr = Simulator(model).run(sc, 0.1, 30.0, with_energy=False)
    assert tr.outcome.value == "returned_to_sep" and tr.t[-1] < 120.0 - 1e-9, tr.message
    for call in (lambda: energyfn.sensitivity(model, "bus16", 0.1, energy="paper"),
                 lambda: energyfn.screen(case39m, "line-trips", tmp_path / "s", t_clear=0.1,
                                         energy="paper")):
        with pytest.raises(EnergyfnError, match="no infinite bus"):
            call()
    assert not (tmp_path / "s").exists()
    out, png = tmp_path / "r.csv", tmp_path / "r.png"
    r = CliRunner().invoke(app, ["simulate", case39m.file, "--fault", "bus16", "--tc", "0.1",
                                 "--t-end", "2", "--out", str(out), "--plot", str(png)])
    assert r.exit_code == 0, r.output
    assert out.stat().st_size > 0 and png.stat().st_size > 0


def test_a_machine_slack_needs_a_generator_at_the_slack_bus(tmp_path):
    from energyfn.errors import CaseError

    text = case_toml(str(MODELS / "case39.m"), slack_kind="machine")
    p = tmp_path / "b.toml"
    p.write_text(text.replace("bus = 31", "bus = 1", 1))
    with pytest.raises(CaseError, match="generator at the slack bus") as e:
        energyfn.load_case(p)
    assert "slack.bus" in str(e.value)
