"""Power flow and synchronous machines: the power flow against MATPOWER's stored solution,
the SEP at the power-flow operating point, machine powers by direct phasor arithmetic on
the unreduced network, machine parameter keys."""

from dataclasses import replace

import json
import numpy as np
import pytest

import energyfn
from energyfn.data.io.matpower import read_matpower
from energyfn.network.machines import machine_generators, power_flow
from energyfn.network.reduction import build_ybus
from energyfn.network.powerflow import solve_power_flow
from helpers import MODELS


def test_power_flow_reproduces_the_stored_case39_solution():
    """Every generator PV at its dispatch, constant-power loads: MATPOWER's solved Vm, Va."""
    net = read_matpower(MODELS / "case39.m")
    case = replace(energyfn.load_case("ieee39_inverters"), network=net, gfl=(), gfm=())
    Y = build_ybus(case, loads=False).Y.toarray()
    idx = {int(b): k for k, b in enumerate(net.bus)}
    sl = int(np.flatnonzero(net.bus_type == 3)[0])
    P, Q, Vm = -net.Pd / 100, -net.Qd / 100, np.ones(net.n_bus)
    pv = set()
    for b, pg, vg in zip(net.gen_bus, net.gen_Pg, net.gen_Vg):
        k = idx[int(b)]
        P[k] += pg / 100
        Vm[k] = vg
        pv.add(k)
    pv.discard(sl)
    pf = solve_power_flow(Y, sl, np.array(sorted(pv)), P, Q, Vm)
    Va = np.rad2deg(np.angle(pf.V)) + net.bus_Va[sl]
    assert np.max(np.abs(np.abs(pf.V) - net.bus_Vm)) < 1e-6
    assert np.max(np.abs(Va - net.bus_Va)) < 1e-5
    # the slack's power equals MATPOWER's generator output there
    k31 = int(np.flatnonzero(net.gen_bus == 31)[0])
    assert pf.S[sl].real * 100 + net.Pd[sl] == pytest.approx(net.gen_Pg[k31], abs=1e-3)


@pytest.fixture(scope="module")
def sg39():
    c = energyfn.load_case("ieee39_mixed")
    return c, energyfn.build_model(c)


def test_sep_is_the_power_flow_operating_point(sg39):
    c, m = sg39
    assert [g.kind for g in c.gfm].count("machine") == 5
    sep = energyfn.find_sep(m)
    assert sep.stable
    assert np.max(np.abs(sep.delta - np.array(c.init_delta))) < 1e-9
    # independent: the GFL currents deliver P, Q at the power-flow voltage magnitudes
    c0 = replace(c, network=read_matpower(MODELS / "case39.m"),
                 gfm=tuple(g for g in c.gfm if g.kind == "inverter"), init_delta=None)
    pf, idx = power_flow(c0, machine_generators(c0))
    for i, g in enumerate(c.gfl):
        u = abs(pf.V[idx[g.bus]])
        assert sep.iref[i] * u == pytest.approx(g.P, abs=1e-9)
        assert -sep.iref[c.n + i] * u == pytest.approx(g.Q, abs=1e-9)


def test_machine_powers_equal_phasor_arithmetic_on_the_unreduced_network(sg39):
    """At random angles: E' at every internal node, U at the GFMs, the slack, GFL currents;
    solve the full network (loads as impedances at the power-flow voltages) and compare
    P = Re(V conj(I)) at every GFM and machine with the model's P_M."""
    c, m = sg39
    sep = energyfn.find_sep(m)
    full = build_ybus(c)
    Y = full.Y.toarray()
    n, M = m.n, m.m
    a = full.alpha
    rng = np.random.default_rng(5)
    for _ in range(5):
        d = sep.delta + rng.uniform(-0.5, 0.5, m.N)
        u = np.zeros(Y.shape[0], complex)
        U = np.array([g.U for g in c.gfm])
        u[a[n:n + M]] = U * np.exp(1j * d[n:])
        u[a[-1]] = c.slack.U
        known = np.concatenate([a[n:n + M], [a[-1]]])
        free = np.array([k for k in range(Y.shape[0]) if k not in set(known.tolist())])
        inj = np.zeros(free.size, complex)
        pos = {k: j for j, k in enumerate(free)}
        for i in range(n):
            inj[pos[a[i]]] = (sep.iref[i] + 1j * sep.iref[n + i]) * np.exp(1j * d[i])
        u[free] = np.linalg.solve(Y[np.ix_(free, free)], inj - Y[np.ix_(free, known)] @ u[known])
        P_direct = (u[a[n:n + M]] * np.conj((Y @ u)[a[n:n + M]])).real
        x = np.concatenate([d, np.zeros(m.N)])
        P_model = np.asarray(m.outputs(x, sep.p, sep.iref, sep.net)[3]).ravel()
        assert np.allclose(P_model, P_direct, atol=1e-9)


def test_machine_parameter_keys(sg39):
    c, _ = sg39
    sg = [g for g in c.gfm if g.kind == "machine"]
    c2 = c.with_params({"sg.H": 6.0, "sg2.D": 2.0})
    sg2 = [g for g in c2.gfm if g.kind == "machine"]
    for a, b in zip(sg, sg2):
        assert b.J == pytest.approx(2 * 6.0 * a.mbase / c.base.S_base)
    assert sg2[1].D == pytest.approx(2.0 * sg[1].mbase / c.base.S_base)
    with pytest.raises(energyfn.CaseError):
        c.with_params({"sg.KP": 1.0})


def test_fault_and_trip_on_machines_and_inverters_is_sound(sg39):
    _, m = sg39
    r = energyfn.critical_clearing_time(m, "bus16_fault")
    # the simulated CCT is the largest stable t_c of the bisection: the true one is within
    # its 1 ms tolerance above; the confirmed (proved) CCT cannot exceed that
    assert r.cct_confirmed is not None and r.cct_confirmed <= r.cct_simulation + 1e-3
    a = energyfn.assess(m, "bus26_trip_26_29", 0.1, simulate=True)
    assert a.predicted != "stable" or a.simulated == "returned_to_sep"


def test_case_new_and_a_bare_matpower_file(tmp_path):
    from typer.testing import CliRunner

    from energyfn.cli.app import app

    out = tmp_path / "c39.toml"
    r = CliRunner().invoke(app, ["case", "new", str(MODELS / "case39.m"), "--gfm", "30,32",
                                 "--gfl", "33,34", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "2 GFL, 2 GFM, 5 machines" in r.output
    c = energyfn.load_case(out)
    assert [g.bus for g in c.gfl] == [33, 34] and c.gfl[0].P == pytest.approx(6.32)
    assert [g.bus for g in c.gfm if g.kind == "inverter"] == [30, 32]
    # the same from the bare MATPOWER file, and machines only
    r = CliRunner().invoke(app, ["sep", str(MODELS / "case39.m"), "--gfm", "30,32", "--gfl",
                                 "33,34", "--json"])
    assert r.exit_code == 0, r.output
    import json

    d = json.loads(r.output)
    assert d["stable"] and len(d["states"]) == 2 * 9
    r = CliRunner().invoke(app, ["sep", str(MODELS / "case9.m"), "--json"])
    assert r.exit_code == 0 and len(json.loads(r.output)["states"]) == 2 * 2   # 2 machines
    r = CliRunner().invoke(app, ["case", "new", str(MODELS / "case39.m"), "--gfm", "31",
                                 "--out", str(out)])
    assert r.exit_code == 2 and "slack" in r.output


@pytest.mark.parametrize("name", list(energyfn.data.io.toml.BUNDLED_CASES))
def test_every_bundled_case_loads_with_a_stable_sep(name):
    c = energyfn.load_case(name)
    m = energyfn.build_model(c)
    sep = energyfn.find_sep(m)
    assert sep.stable
    if c.init_delta is not None:                       # power-flow initialised
        assert np.max(np.abs(sep.delta - np.array(c.init_delta))) < 1e-8
    if m.N <= 60:                 # the 393-device ACTIVSg2000 case: benchmarks/bench_scale.py
        r = energyfn.critical_clearing_time(m, "ug_sag", "simulation")
        assert r.cct_simulation is not None and 0 < r.cct_simulation < 2


def test_stock_case300_with_inverters_has_a_stable_sep(tmp_path):
    """Stock MATPOWER case300, loads untouched: the six largest machines replaced by GFM
    inverters, the next three (700, 696, 623 MW) by GFL inverters, the other 59 generators
    classical machines."""
    from energyfn.network.machines import case_toml

    p = tmp_path / "c300.toml"
    p.write_text(case_toml(str(MODELS / "case300.m"), [191, 119, 7130, 7003, 186, 187],
                           [7139, 143, 7002]))
    c = energyfn.load_case(p)
    net = read_matpower(MODELS / "case300.m")
    assert np.array_equal(c.network.Pd[:net.n_bus], net.Pd)         # loads untouched
    m = energyfn.build_model(c)
    sep = energyfn.find_sep(m)
    assert sep.stable and (m.n, m.m) == (3, 65)


def test_power_flow_equals_pypower_with_inverters_and_machines():
    """ieee39_mixed's operating point (machines PV at their dispatch, GFMs PV at (P, U), GFLs as
    PQ injections, constant-power loads) against pypower's Newton power flow."""
    pypower = pytest.importorskip("pypower.api")
    c = energyfn.load_case("ieee39_mixed")
    c0 = replace(c, network=read_matpower(MODELS / "case39.m"),
                 gfm=tuple(g for g in c.gfm if g.kind == "inverter"), init_delta=None)
    pf, idx = power_flow(c0, machine_generators(c0))
    ppc = pypower.case39()
    bus, gen = ppc["bus"], ppc["gen"]
    inv = {g.bus: g for g in (*c0.gfl, *c0.gfm)}
    for k in range(gen.shape[0]):
        b = int(gen[k, 0])
        if b in inv and b in {g.bus for g in c0.gfl}:
            g = inv[b]
            gen[k, 7] = 0                                  # the GFL replaces the machine:
            r = int(np.flatnonzero(bus[:, 0] == b)[0])     # a PQ injection at its bus
            bus[r, 1] = 1
            bus[r, 2] -= 100 * g.P
            bus[r, 3] -= 100 * g.Q
        elif b in inv:
            gen[k, 1], gen[k, 5] = 100 * inv[b].P, inv[b].U
    res, ok = pypower.runpf(ppc, pypower.ppoption(VERBOSE=0, OUT_ALL=0, PF_TOL=1e-12))
    assert ok
    rb = res["bus"]
    for r in range(rb.shape[0]):
        v = pf.V[idx[int(rb[r, 0])]]
        assert abs(v) == pytest.approx(rb[r, 7], abs=1e-6)
        assert np.rad2deg(np.angle(v)) + c0.network.bus_Va[idx[31]] == pytest.approx(
            rb[r, 8], abs=1e-5)


def test_dyr_machine_data(tmp_path):
    """GENCLS, GENROU and GENSAL records set H, D (and X'd) per bus; the TOML override wins."""
    from helpers import MODELS as M

    (tmp_path / "c39.dyr").write_text(
        "35 'GENCLS' 1 5.5 2.0 /\n"
        "36 'GENROU' 1  7.0 0.03 0.7 0.05  4.5 1.5  1.8 1.7 0.3 0.55 0.25 0.2 0.1 0.4 /\n"
        "37 'GENSAL' 1  5.0 0.05 0.1  3.5 0.0  1.1 0.7 0.28 0.2 0.15 0.1 0.3 /\n"
        "38 'IEEET1' 1 0 400 0.04 7.3 -7.3 1 0.8 0 0.03 1 0 0 0 0 /\n")
    text = (M / "ieee39_mixed.toml").read_text().replace('network = "case39.m"',
                                                       f'network = "{M / "case39.m"}"')
    text = text.replace('loads = "powerflow"', 'loads = "powerflow"\ndyr = "c39.dyr"')
    p = tmp_path / "c.toml"
    p.write_text(text)
    c = energyfn.load_case(p)
    sg = {g.name: g for g in c.gfm if g.kind == "machine"}       # SG1..SG5 at buses 35..39
    assert sg["SG1"].J == pytest.approx(2 * 5.5 * sg["SG1"].mbase / 100)
    assert sg["SG1"].D == pytest.approx(2.0 * sg["SG1"].mbase / 100)
    assert sg["SG2"].J == pytest.approx(2 * 4.5 * sg["SG2"].mbase / 100)
    assert sg["SG3"].J == pytest.approx(2 * 3.5 * sg["SG3"].mbase / 100) and sg["SG3"].D == 0
    assert sg["SG5"].J == pytest.approx(2 * 50.0 * sg["SG5"].mbase / 100)   # override, bus 39
    # X'd of the GENROU record (0.3) moves that machine's internal EMF against the default
    ref = {g.name: g for g in energyfn.load_case("ieee39_mixed").gfm if g.kind == "machine"}
    assert sg["SG2"].U != pytest.approx(ref["SG2"].U, abs=1e-6)
    (tmp_path / "c39.dyr").write_text("35 'GENCLS' 1 x 2.0 /\n")
    with pytest.raises(energyfn.CaseError, match="GENCLS"):
        energyfn.load_case(p)


SMIB_SG = ("function mpc = smib_sg\nmpc.version = '2';\nmpc.baseMVA = 100;\n"
           "mpc.bus = [\n1 3 0 0 0 0 1 1 0 0 1 1.1 0.9;\n2 2 0 0 0 0 1 1 0 0 1 1.1 0.9;\n{b3}];\n"
           "mpc.gen = [\n1 0 0 0 0 1 100 1 0 0 0 0 0 0 0 0 0 0 0 0 0;\n{g2}];\n"
           "mpc.branch = [\n1 2 0 0.2 0 0 0 0 0 0 1 -360 360;\n{br}];\n")


def _smib_machine(tmp_path, H=3.0, D=0.0, xd=0.25, Pg=50.0):
    net = tmp_path / "smib_sg.m"
    net.write_text(SMIB_SG.format(b3="", g2=f"2 {Pg} 0 0 0 1.0 100 1 0 0 0 0 0 0 0 0 0 0 0 0 0;\n",
                                  br=""))
    p = tmp_path / "smib_sg.toml"
    p.write_text(f'[case]\nname = "smib_sg"\nnetwork = "{net}"\n\n[slack]\nbus = 1\nU = 1.0\n\n'
                 f'[machines]\nH = {H}\nD = {D}\nxd_p = {xd}\n\n[faults.ug_sag]\n'
                 f'type = "slack_voltage"\nU_fault = 0.0\n')
    return energyfn.load_case(p)


def test_single_machine_reproduces_the_equal_area_cct(tmp_path):
    """A classical machine (H = 3 s, x'_d = 0.25, D = 1e-4: D = 0 leaves the SEP on the
    imaginary axis) behind a lossless line on the infinite bus: the energy CCT of a
    slack-voltage collapse (first exit) equals the equal-area CCT computed here from E'
    (phasor arithmetic on the hand-solved power flow)."""
    c = _smib_machine(tmp_path, D=1e-4)
    m = energyfn.build_model(c)
    assert (m.n, m.m) == (0, 1)
    Pm, J, ob = 0.5, 2 * 3.0 * 100 / 100, 2 * np.pi * c.base.f
    # power flow by hand: |V2| = 1, P = 0.5 over x = 0.2 -> angle, then E' = V + j x'_d I
    th = np.arcsin(Pm * 0.2 / 1.0)
    V2 = np.exp(1j * th)
    I = (V2 - 1.0) / (1j * 0.2)
    E = V2 + 1j * 0.25 * I
    X = 0.45
    Pmax = abs(E) / X
    d0 = np.angle(E)
    dmax = np.pi - d0
    dcr = np.arccos(Pm * (dmax - d0) / Pmax + np.cos(dmax))
    t_eac = np.sqrt(2 * J * (dcr - d0) / (ob * Pm))          # P_e = 0 while U_g = 0
    sep = energyfn.find_sep(m)
    assert sep.delta[0] == pytest.approx(d0, abs=1e-9)
    for crit in ("pebs", "cuep"):             # first exit, V_cr at the exit point / CUEP
        r = energyfn.critical_clearing_time(m, "ug_sag", "energy", criterion=crit,
                                            confirm=False)
        assert r.cct_energy == pytest.approx(t_eac, abs=1e-4)
    # the simulated CCT is only defined with damping (D = 1e-4 never settles): with D = 2
    # the machine survives somewhat longer faults than the undamped equal-area bound
    m2 = energyfn.build_model(_smib_machine(tmp_path, D=2.0))
    r2 = energyfn.critical_clearing_time(m2, "ug_sag", "simulation")
    assert t_eac < r2.cct_simulation < 1.2 * t_eac


def test_machine_equals_a_gfm_behind_its_transient_reactance(tmp_path):
    """The same machine written by hand as a GFM inverter on an extra bus joined to the
    terminal bus by j x'_d (J = 2H S_n/S_base, U = |E'|, P = P_g): same SEP, same
    trajectory after a sag (so machines need no special case anywhere)."""
    c = _smib_machine(tmp_path, D=1.5)
    m = energyfn.build_model(c)
    sg = c.gfm[0]
    net = tmp_path / "smib_gfm.m"
    net.write_text(SMIB_SG.format(b3="3 2 0 0 0 0 1 1 0 0 1 1.1 0.9;\n", g2="",
                                  br="2 3 0 0.25 0 0 0 0 0 0 1 -360 360;\n"))
    p = tmp_path / "smib_gfm.toml"
    p.write_text(f'[case]\nname = "smib_gfm"\nnetwork = "{net}"\n\n[slack]\nbus = 1\nU = 1.0\n\n'
                 f'[[gfm]]\nbus = 3\nP = {sg.P}\nU = {sg.U}\nJ = {sg.J}\nD = {sg.D}\n\n'
                 f'[faults.ug_sag]\ntype = "slack_voltage"\nU_fault = 0.0\n')
    m2 = energyfn.build_model(energyfn.load_case(p))
    s1, s2 = energyfn.find_sep(m), energyfn.find_sep(m2)
    assert np.allclose(s1.x, s2.x, atol=1e-9)
    a = energyfn.simulate(m, "ug_sag", 0.12, 5.0)
    b = energyfn.simulate(m2, "ug_sag", 0.12, 5.0)
    assert a.t.shape == b.t.shape and np.max(np.abs(a.x - b.x)) < 1e-7


@pytest.mark.parametrize("name", ["case118.m", "case300.m", "case_ACTIVSg2000.m"])
def test_sparse_power_flow_equals_pypower_on_standard_networks(name):
    """Every in-service generator PV at its dispatch, constant-power loads, no Q limits:
    the sparse Newton power flow equals pypower's runpf (MATPOWER's algorithm)."""
    pypower = pytest.importorskip("pypower.api")
    from matpowercaseframes import CaseFrames

    net = read_matpower(MODELS / name)
    base = energyfn.load_case("ieee39_inverters")
    sl = int(np.flatnonzero(net.bus_type == 3)[0])
    case = replace(base, network=net, gfl=(), gfm=(),
                   slack=replace(base.slack, bus=int(net.bus[sl])))
    idx = {int(b): k for k, b in enumerate(net.bus)}
    P, Q, Vm = -net.Pd / 100, -net.Qd / 100, np.ones(net.n_bus)
    pv = set()
    for b, pg, vg, st in zip(net.gen_bus, net.gen_Pg, net.gen_Vg, net.gen_status):
        if st > 0:
            k = idx[int(b)]
            P[k] += pg / 100
            Vm[k] = vg
            pv.add(k)
    Vm[sl] = net.bus_Vm[sl]
    pv.discard(sl)
    pf = solve_power_flow(build_ybus(case, loads=False).Y, sl, np.array(sorted(pv)), P, Q, Vm,
                          Va0=np.deg2rad(net.bus_Va - net.bus_Va[sl]))
    cf = CaseFrames(str(MODELS / name))
    num = lambda df, k: df.select_dtypes("number").values[:, :k].astype(float)  # noqa: E731
    ppc = {"version": "2", "baseMVA": float(cf.baseMVA), "bus": num(cf.bus, 13),
           "gen": num(cf.gen, 21), "branch": num(cf.branch, 13)}
    res, ok = pypower.runpf(ppc, pypower.ppoption(VERBOSE=0, OUT_ALL=0, PF_TOL=1e-12,
                                                  ENFORCE_Q_LIMS=0))
    assert ok
    rb = res["bus"]
    V = pf.V[[idx[int(b)] for b in rb[:, 0]]]
    assert np.max(np.abs(np.abs(V) - rb[:, 7])) < 1e-6
    assert np.max(np.abs(np.rad2deg(np.angle(V)) + net.bus_Va[sl] - rb[:, 8])) < 1e-5


def test_replace_table_equals_the_written_out_inverters(tmp_path):
    """``[replace] gfm = [30, 32], gfl = [33, 34]`` (P, Q, U from the dispatch, default
    gains) gives the bundled ieee39_mixed, whose inverters are written out in full."""
    import re

    text = (MODELS / "ieee39_mixed.toml").read_text()
    text = re.sub(r"\[\[(gfl|gfm)\]\]\n(?:[^\[\n][^\n]*\n)*", "", text)
    text = text.replace('network = "case39.m"', f'network = "{MODELS / "case39.m"}"')
    text = text.replace("[machines]", "[replace]\ngfm = [30, 32]\ngfl = [33, 34]\n\n[machines]")
    p = tmp_path / "rep.toml"
    p.write_text(text)
    a, b = energyfn.load_case(p), energyfn.load_case("ieee39_mixed")
    assert [g.bus for g in a.gfl] == [33, 34] and [g.name for g in a.gfl] == ["GFL@33", "GFL@34"]
    ma, mb = energyfn.build_model(a), energyfn.build_model(b)
    assert np.allclose(ma.p0, mb.p0, rtol=2e-4)          # the file rounds Q to 4 digits
    assert np.allclose(energyfn.find_sep(ma).x, energyfn.find_sep(mb).x, atol=1e-4)
    bad = text.replace("gfl = [33, 34]", "gfl = [33, 14]")
    p.write_text(bad)
    with pytest.raises(energyfn.CaseError, match="replace.gfl.*14"):
        energyfn.load_case(p)


def test_info_lists_every_machine_as_the_data_give_it():
    """info --json: per machine bus, H, D, x'd on S_n and S_n with a flag where raised;
    H and D recomputed from the model's J and D on the system base (J = 2 H S_n / S_base)."""
    from typer.testing import CliRunner

    from energyfn.cli.app import app

    r = CliRunner().invoke(app, ["info", "ieee39_mixed", "--json"])
    assert r.exit_code == 0, r.output
    rows = json.loads(r.output)["machines"]
    case = energyfn.load_case("ieee39_mixed")
    mach = [g for g in case.gfm if g.kind == "machine"]
    assert [m["bus"] for m in rows] == [35, 36, 37, 38, 39] and len(rows) == len(mach)
    from matpowercaseframes import CaseFrames

    gen = CaseFrames(str(MODELS / "case39.m")).gen            # the data, read apart
    mbase = {int(b): float(v) for b, v in zip(gen["GEN_BUS"], gen["MBASE"])}
    pg = {int(b): float(v) for b, v in zip(gen["GEN_BUS"], gen["PG"])}
    for row in rows:
        b = row["bus"]
        assert row["H"] == pytest.approx(50.0 if b == 39 else 4.0)     # [machines] + override
        assert row["D"] == pytest.approx(1.0) and row["xd1"] == 0.25
        assert row["S_n_data"] == mbase[b]
        # raised to |S_g| / 0.9 >= P_g / 0.9 where the MBASE is below the dispatch
        assert row["S_n"] >= max(mbase[b], pg[b] / 0.9) - 1e-9
        assert row["S_n_raised"] == (pg[b] / 0.9 > mbase[b])
