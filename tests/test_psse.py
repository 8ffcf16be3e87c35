"""PSS/E data (.raw, .dyr): the record reader, the branch models against phasor arithmetic
of PSS/E's own two-ideal-transformer branch, a three-winding transformer against its
pairwise impedances, the revisions' layouts, refused sections, and, where ANDES is
installed, every machine's H, D and X'd and the power flow against ANDES's reading of the
same files (ANDES ships them)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from energyfn.data.case import Slack
from energyfn.data.io.matpower import read_network
from energyfn.errors import CaseError
from energyfn.network.machines import load_case, machine_generators, power_flow
from energyfn.network.reduction import build_ybus
from energyfn.data.io.psse import read_dyr, tokens
from helpers import ANDES_CASES, andes, bare_case, needs_andes


def write_raw(tmp_path, rev, buses, branches="", transformers="", extra_sections=None,
              gens="", name="t.raw"):
    """A .raw file of revision ``rev`` with the given record lines (sections after the
    transformers are empty unless ``extra_sections`` gives them: {position: lines})."""
    n_after = 13 if rev <= 33 else 15
    tail = []
    for k in range(n_after):
        tail += (extra_sections or {}).get(k, []) + ["0 / end"]
    head = [f"0, 100.0, {rev}, 0, 0, 60.0 / header", "title one", "title two"]
    if rev >= 35:
        head += ["GENERAL, THRSHZ=0.0001", "0 / END OF SYSTEM-WIDE DATA"]
    sw = ["0 / end of switching devices"] if rev >= 34 else []
    text = "\n".join(head + buses + ["0 / end bus", "0 / end load", "0 / end fixed shunt"]
                     + ([gens] if gens else []) + ["0 / end gen"]
                     + ([branches] if branches else []) + ["0 / end branch"] + sw
                     + ([transformers] if transformers else []) + ["0 / end transformer"]
                     + tail + ["Q"])
    p = tmp_path / name
    p.write_text(text)
    return p


BUSES = ["1,'A',230.0,3,1,1,1,1.02,0.0", "2,'B',115.0,1,1,1,1,1.0,-3.0",
         "3,'C',13.8,1,1,1,1,1.0,-4.0"]


def test_tokens_commas_blanks_quotes_and_defaults():
    assert tokens("1, 'BUS 1/x',  69.0 ,, 3 / comment") == ["1", "BUS 1/x", "69.0", None, "3"]
    assert tokens("  1 'GENROU' 1  6.5  0.06") == ["1", "GENROU", "1", "6.5", "0.06"]
    assert tokens("0 /End of Bus data") == ["0"]


def two_bus_admittance(t1, t2, ang_deg, z, y_mag):
    """PSS/E's branch: bus I - [t1 e^{j ang}:1] - z - [1:t2] - bus J, magnetising admittance
    y_mag at bus I; the 2x2 admittance by injecting unit voltages (phasor arithmetic)."""
    a = t1 * np.exp(1j * np.deg2rad(ang_deg))
    Y = np.zeros((2, 2), dtype=complex)
    for col, (vi, vj) in enumerate(((1, 0), (0, 1))):
        i_z = (vi / a - vj / t2) / z          # current through z, from the I side
        Y[0, col] = i_z / np.conj(a) + y_mag * vi
        Y[1, col] = -i_z / t2
    return Y


@pytest.mark.parametrize("cw", [1, 2])
def test_two_winding_transformer_equals_the_psse_branch(tmp_path, cw):
    t1, t2, ang = 1.05, 0.97, 5.0
    w1, w2 = (t1, t2) if cw == 1 else (t1 * 230.0, t2 * 115.0)      # CW=2: kV
    xf = (f"1,2,0,'1',{cw},2,1,0.002,-0.01,2,'T1',1,1,1.0\n"
          f"0.004,0.12,250.0\n{w1},0.0,{ang},100,100,100,0,0,1.1,0.9,1.1,0.9,33,0,0,0\n{w2},0.0")
    br = "2,3,'1',0.01,0.05,0.02,100,100,100,0.001,0.03,0.0,-0.02,1,1,0.0,1,1.0"
    net = read_network(write_raw(tmp_path, 33, BUSES, br, xf))
    Y = build_ybus(bare_case(net, 1), loads=False).Y.toarray()
    z = complex(0.004, 0.12) * 100 / 250            # CZ = 2: on SBASE1-2 = 250 MVA
    ref = two_bus_admittance(t1, t2, ang, z, complex(0.002, -0.01))
    # line 2-3 with its line shunts GI+jBI at bus 2 and GJ+jBJ at bus 3
    ys = 1 / complex(0.01, 0.05)
    ref3 = np.zeros((3, 3), dtype=complex)
    ref3[:2, :2] = ref
    ref3[1, 1] += ys + 0.01j + complex(0.001, 0.03)
    ref3[2, 2] += ys + 0.01j + complex(0.0, -0.02)
    ref3[1, 2] = ref3[2, 1] = -ys
    np.testing.assert_allclose(Y, ref3, atol=1e-12)


def test_three_winding_transformer_reproduces_its_pairwise_impedances(tmp_path):
    """Star bus eliminated, one winding open: the impedance between the other two is the
    data's Z_12, Z_23, Z_31 (CZ = 1, unit ratios)."""
    z12, z23, z31 = 0.01 + 0.10j, 0.02 + 0.25j, 0.015 + 0.18j
    xf = (f"1,2,3,'1',1,1,1,0,0,2,'T3',1,1,1.0\n"
          f"{z12.real},{z12.imag},100,{z23.real},{z23.imag},100,{z31.real},{z31.imag},100,"
          "1.0,0.0\n1.0,0,0,100,100,100,0,0,1.1,0.9,1.1,0.9,33,0,0,0\n"
          "1.0,0,0,100,100,100,0,0,1.1,0.9,1.1,0.9,33,0,0,0\n"
          "1.0,0,0,100,100,100,0,0,1.1,0.9,1.1,0.9,33,0,0,0")
    net = read_network(write_raw(tmp_path, 33, BUSES, "", xf))
    assert net.n_bus == 4 and net.bus[-1] == 4            # the star bus
    Y = build_ybus(bare_case(net, 1), loads=False).Y.toarray()
    Yr = Y[:3, :3] - np.outer(Y[:3, 3], Y[3, :3]) / Y[3, 3]
    for (i, j), z in {(0, 1): z12, (1, 2): z23, (2, 0): z31}.items():
        k = 3 - i - j
        keep = [i, j]
        # winding k open: its bus carries no current, so it is eliminated too
        Yk = Yr[np.ix_(keep, keep)] - np.outer(Yr[keep, k], Yr[k, keep]) / Yr[k, k]
        # the 2-port of a series impedance: [[y, -y], [-y, y]]
        np.testing.assert_allclose(Yk, np.array([[1, -1], [-1, 1]]) / z, rtol=1e-12)


def test_revisions_33_34_35_give_the_same_network(tmp_path):
    gen33 = "1,'1',50.0,10.0,99,-99,1.02,0,120.0,0,0.25,0,0,1,1,100,200,0,1,1.0"
    gen35 = "1,'1',50.0,10.0,99,-99,1.02,0,0,120.0,0,0.25,0,0,1,1,100,200,0,0,1,1.0"
    br33 = "1,2,'1',0.01,0.1,0.02,100,100,100,0.001,0.002,0.003,0.004,1,1,0,1,1.0"
    br35 = ("1,2,'1',0.01,0.1,0.02,'L1'," + ",".join(["100"] * 12)
            + ",0.001,0.002,0.003,0.004,1,1,0,1,1.0")
    b35 = [b + ",1.1,0.9,1.1,0.9" for b in BUSES]
    nets = [read_network(write_raw(tmp_path, 33, BUSES, br33, gens=gen33, name="a.raw")),
            read_network(write_raw(tmp_path, 34, BUSES, br35, gens=gen35, name="b.raw")),
            read_network(write_raw(tmp_path, 35, b35, br35, gens=gen35, name="c.raw"))]
    for n in nets:
        assert n.gen_mbase.tolist() == [120.0] and n.gen_xsource.tolist() == [0.25]
        assert n.gen_Pg.tolist() == [50.0] and n.gen_id == ("1",)
        np.testing.assert_array_equal(n.sh_f, [0.001 + 0.002j])
        np.testing.assert_array_equal(n.sh_t, [0.003 + 0.004j])
        np.testing.assert_array_equal(n.bus_Va, nets[0].bus_Va)


def test_unmodelled_sections_are_refused_by_name(tmp_path):
    dc = {1: ["1, 1, 100.0, 500.0, 0, 0, 0, 0"]}       # a two-terminal dc line
    with pytest.raises(CaseError, match="two-terminal dc lines") as e:
        read_network(write_raw(tmp_path, 33, BUSES, extra_sections=dc))
    assert "two terminal dc data" in str(e.value)
    with pytest.raises(CaseError, match="unknown bus"):
        read_network(write_raw(tmp_path, 33, BUSES,
                               "1,7,'1',0.01,0.1,0,100,100,100,0,0,0,0,1,1,0,1,1.0"))
    with pytest.raises(CaseError, match="not a number") as e:
        read_network(write_raw(tmp_path, 33, BUSES,
                               "1,2,'1',0.01,abc,0,100,100,100,0,0,0,0,1,1,0,1,1.0"))
    assert "field 5 (X)" in str(e.value)


def test_dyr_one_machine_per_bus_and_id(tmp_path):
    p = tmp_path / "x.dyr"
    p.write_text("  23 'GENROU' 1 5.6 0.03 0.35 0.05 2.4467 0.0 2.0 1.9 0.2445 0.4 0.2 0.15"
                 " 0.1 0.3 /\n  23 'GENROU' 2 5.2 0.03 0.35 0.05 6.2 0.0 2.0 1.9 0.546 0.4"
                 " 0.2 0.15 0.1 0.3 /\n 23 'TGOV1' 1 0.03 0.5 1 0.3 1 2 0 /\n"
                 " 5 'GENCLS' 1 3.5 1.5 /\n 7 'GENSAL' 1 5 0.05 0.1 4.2 0.5 1.1 0.7 0.3 0.2"
                 " 0.1 0.1 0.3 /\n")
    p.write_text(p.read_text() + " 9 'GENCLS' 1 2.0 0.0 / a comment, 8 'GENCLS' 1 1 1\n"
                 " 10 'GENCLS' 1 3.0 1.0 /\n")
    d = read_dyr(p)
    assert (10, "1") in d and (8, "1") not in d        # what follows '/' is a comment
    assert d[(23, "1")]["H"] == 2.4467 and d[(23, "2")]["H"] == 6.2
    assert d[(23, "2")]["xd_p"] == 0.546 and "xd_p" not in d[(5, "1")]
    assert (d[(7, "1")]["H"], d[(7, "1")]["D"], d[(7, "1")]["xd_p"]) == (4.2, 0.5, 0.3)
    p.write_text(p.read_text() + " 5 'GENCLS' 1 3.0 0.0 /\n")
    with pytest.raises(CaseError, match="two machine records"):
        read_dyr(p)


# --------------------------------------------------------------------------------------
# against ANDES's reading of the files it ships
FILES = {"ieee14": ("ieee14/ieee14.raw", "ieee14/ieee14.dyr"),
         "kundur": ("kundur/kundur.raw", "kundur/kundur_full.dyr"),
         "npcc": ("npcc/npcc.raw", "npcc/npcc_full.dyr")}


def _andes(raw, dyr):
    andes.config_logger(stream_level=40)
    ss = andes.load(str(ANDES_CASES / raw), addfile=str(ANDES_CASES / dyr), setup=True,
                    no_output=True, default_config=True)
    return ss


def _new_case(tmp_path, raw, dyr, damping="data", name="c.toml"):
    """``case new`` of an ANDES grid; ``--damping data`` (the .dyr's D = 0) unless told."""
    from typer.testing import CliRunner

    from energyfn.cli.app import app

    out = tmp_path / name
    r = CliRunner().invoke(app, ["case", "new", str(ANDES_CASES / raw), "--dyr",
                                 str(ANDES_CASES / dyr), "--out", str(out)]
                           + (["--damping", damping] if damping else []))
    assert r.exit_code == 0, r.output
    return out


@needs_andes
@pytest.mark.parametrize("name", sorted(FILES))
def test_machines_equal_andes_readings(tmp_path, name):
    raw, dyr = FILES[name]
    ss = _andes(raw, dyr)
    sub = {i: str(s) for mdl in (ss.PV, ss.Slack) for i, s in zip(mdl.idx.v, mdl.subidx.v)}
    ref = {}
    for mdl in (ss.GENROU, ss.GENCLS):
        for b, g, M, D, x in zip(mdl.bus.v, mdl.gen.v, mdl.M.vin, mdl.D.vin, mdl.xd1.vin):
            ref[(int(b), sub[g])] = (M / 2, D, x)
    from typer.testing import CliRunner

    from energyfn.cli.app import app

    r = CliRunner().invoke(app, ["info", str(_new_case(tmp_path, raw, dyr)), "--json"])
    got = {(m["bus"], m["id"]): (m["H"], m["D"], m["xd1"]) for m in json.loads(r.output)["machines"]}
    slack = int(ss.Slack.bus.v[0])
    assert set(got) == {k for k in ref if k[0] != slack}      # the slack is the infinite bus
    for k, v in got.items():
        np.testing.assert_allclose(v, ref[k], rtol=1e-12, err_msg=str(k))


def _andes_ybus(ss):
    """ANDES's bus admittance matrix: its lines and transformers, plus its shunts."""
    import warnings

    import kvxopt

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        Y = np.array(kvxopt.matrix(ss.Line.build_y()))
    buses = list(ss.Bus.idx.v)
    for b, g, bb, u in zip(ss.Shunt.bus.v, ss.Shunt.g.v, ss.Shunt.b.v, ss.Shunt.u.v):
        Y[buses.index(b), buses.index(b)] += u * (g + 1j * bb)
    return Y, buses


@needs_andes
@pytest.mark.parametrize("name", sorted(FILES) + ["wecc"])
def test_ybus_and_power_flow_equal_andes(name):
    raw = FILES[name][0] if name in FILES else "wecc/wecc.raw"
    andes.config_logger(stream_level=40)
    ss = andes.load(str(ANDES_CASES / raw), setup=True, no_output=True, default_config=True)
    net = read_network(ANDES_CASES / raw)
    sl = int(ss.Slack.bus.v[0])
    case = replace(bare_case(net, sl), slack=Slack(bus=sl, U=float(ss.Slack.v0.v[0])))
    Ya, buses = _andes_ybus(ss)
    order = [list(net.bus).index(b) for b in buses]
    Y = build_ybus(case, loads=False).Y.toarray()[np.ix_(order, order)]
    np.testing.assert_allclose(Y, Ya, rtol=0, atol=1e-12 * np.abs(Ya).max())
    ss.PFlow.config.tol = 1e-10           # (its default stops at 1e-6; wecc does not reach 1e-13)
    ss.PFlow.run()
    pf, idx = power_flow(case, machine_generators(case))
    V = np.array([pf.V[idx[b]] for b in buses])
    Va = ss.Bus.v.v * np.exp(1j * (ss.Bus.a.v - ss.Bus.a.v[buses.index(sl)]))
    # ANDES's solution leaves up to 8e-6 p.u. of P mismatch under its own Y-bus (measured on
    # kundur); energyfn's < 1e-10. So the voltages agree to that level, not to round-off.
    np.testing.assert_allclose(np.abs(V), np.abs(Va), atol=1e-5)
    np.testing.assert_allclose(np.angle(V / Va), 0, atol=2e-5)


def test_case_new_from_raw_cli_writes_notes_and_refuses_bad_data(tmp_path):
    from typer.testing import CliRunner

    from energyfn.cli.app import app

    gen = "2,'1',50.0,10.0,99,-99,1.0,0,120.0,0,0.3,0,0,1,1,100,200,0,1,1.0"
    br = ("1,2,'1',0.01,0.1,0.02,100,100,100,0,0,0,0,1,1,0,1,1.0\n"
          "2,3,'1',0.01,0.1,0.02,100,100,100,0,0,0,0,1,1,0,1,1.0")
    pv = [BUSES[0], BUSES[1].replace(",1,1,1,1,1.0,", ",2,1,1,1,1.0,"), BUSES[2]]
    raw = write_raw(tmp_path, 33, pv, br, gens=gen,
                    extra_sections={10: ["1, 1, 0, 1, 1.1, 0.9, 0, 100, '', 20.0"]})   # switched shunt
    dyr = tmp_path / "t.dyr"
    dyr.write_text("2 'GENCLS' 1 3.5 2.0 /\n")
    out = tmp_path / "c.toml"
    r = CliRunner().invoke(app, ["case", "new", str(raw), "--dyr", str(dyr), "--out", str(out)])
    assert r.exit_code == 0, r.output
    text = out.read_text()
    assert "switched shunt at bus 1: fixed at BINIT = 20" in text      # recorded in the file
    info = json.loads(CliRunner().invoke(app, ["info", str(out), "--json"]).output)
    (m,) = info["machines"]
    assert (m["bus"], m["id"], m["H"], m["D"], m["xd1"], m["S_n"]) == (2, "1", 3.5, 2.0, 0.3, 120.0)
    assert any("BINIT" in n for n in info["notes"])
    bad = tmp_path / "bad.raw"
    bad.write_text(raw.read_text().replace("0.01,0.1,0.02", "0.01,x,0.02", 1))
    out2 = tmp_path / "c2.toml"
    r = CliRunner().invoke(app, ["case", "new", str(bad), "--out", str(out2)])
    assert r.exit_code == 2 and not out2.exists()
    assert "bad.raw" in r.output and "field 5 (X)" in r.output and "Traceback" not in r.output


def test_slack_machine_from_the_command_line(tmp_path):
    from typer.testing import CliRunner

    from energyfn.cli.app import app
    from helpers import MODELS

    out = tmp_path / "c.toml"
    r = CliRunner().invoke(app, ["case", "new", str(MODELS / "case39.m"), "--slack", "machine",
                                 "--out", str(out)])
    assert r.exit_code == 0, r.output
    info = json.loads(CliRunner().invoke(app, ["info", str(out), "--json"]).output)
    assert 31 in [m["bus"] for m in info["machines"]] and len(info["machines"]) == 10
    r = CliRunner().invoke(app, ["assess", str(out), "--fault", "bus16", "--tc", "0.1"])
    assert r.exit_code == 0 and "verdict: stable" in r.output, r.output      # tef (C23)
    r = CliRunner().invoke(app, ["assess", str(out), "--fault", "bus16", "--tc", "0.1",
                                 "--energy", "paper"])
    assert r.exit_code == 2 and "no infinite bus" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(app, ["case", "new", str(MODELS / "case39.m"), "--slack", "bogus",
                                 "--out", str(tmp_path / "d.toml")])
    assert r.exit_code == 2 and "--slack" in r.output


@needs_andes
def test_undamped_psse_ieee14_has_a_finite_simulated_cct(tmp_path):
    """ANDES's ieee14 (.raw + .dyr, GENROU with D = 0) read directly: the SEP is marginal
    (undamped, docs/method.md C17) and the bisection by simulation still finds a CCT."""
    import energyfn
    from energyfn.verdict.cct import cct_simulation
    from energyfn.simulation.scenario import scenario
    from energyfn.simulation.simulate import Simulator

    case = load_case(_new_case(tmp_path, *FILES["ieee14"]))
    assert all(g.D == 0 for g in case.gfm)
    model = energyfn.build_model(case)
    sc = scenario(model, "bus4")
    assert sc.sep_pre.marginal
    cct, n, _ = cct_simulation(Simulator(model), sc, tol=1e-3)
    assert cct is not None and 0.2 < cct < 1.0, cct


def test_loads_shunts_and_isolated_buses(tmp_path):
    """PL + IP|V| constant power, YP/YQ as the bus shunt (YQ < 0 inductive: -YQ Mvar
    consumed at 1 p.u.), a fixed shunt, an out-of-service load; an isolated bus (IDE = 4)
    left out with its branch, with a note."""
    buses = BUSES + ["4,'D',13.8,4,1,1,1,1.0,0.0"]
    loads = ["2,'1',1,1,1,40.0,10.0,5.0,2.0,3.0,-4.0,1,1",
             "2,'2',0,1,1,99.0,99.0,0,0,0,0,1,1",
             "3,'1',1,1,1,10.0,-5.0,0,0,0,0,1,1"]
    head = ["0, 100.0, 33, 0, 0, 60.0", "t1", "t2"]
    br = ["1,2,'1',0.01,0.1,0.02,100,100,100,0,0,0,0,1,1,0,1,1.0",
          "2,3,'1',0.01,0.1,0.02,100,100,100,0,0,0,0,1,1,0,1,1.0",
          "3,4,'1',0.01,0.1,0.0,100,100,100,0,0,0,0,0,1,0,1,1.0"]
    body = (head + buses + ["0 / end bus"] + loads + ["0 / end load", "3,'1',1,2.0,15.0",
            "0 / end fixed shunt", "0 / end gen"] + br + ["0 / end branch",
            "0 / end transformer"] + ["0 /"] * 13 + ["Q"])
    p = tmp_path / "l.raw"
    p.write_text("\n".join(body))
    net = read_network(p)
    assert net.bus.tolist() == [1, 2, 3] and net.f_bus.size == 2
    assert any("isolated buses" in n and n.endswith(": 4") for n in net.notes)
    i2, i3 = net.index(2), net.index(3)
    assert net.Pd[i2] == pytest.approx(40.0 + 5.0 * 1.0) and net.Qd[i2] == pytest.approx(12.0)
    assert (net.Gs[i2], net.Bs[i2]) == (3.0, -4.0)
    assert (net.Pd[i3], net.Qd[i3], net.Gs[i3], net.Bs[i3]) == (10.0, -5.0, 2.0, 15.0)
    assert any("constant-current" in n for n in net.notes)


@needs_andes
def test_network_table_names_a_raw_file(tmp_path):
    """``[network] file = "x.raw"`` (the issue's spelling) beside ``[case] network``; both
    at once is an error naming the field."""
    src = _new_case(tmp_path, *FILES["kundur"]).read_text()
    line = next(ln for ln in src.splitlines() if ln.startswith("network = "))
    p = tmp_path / "n.toml"
    p.write_text(src.replace(line, "") + "\n[network]\nfile = " + line.split("=", 1)[1] + "\n")
    a, b = load_case(p), load_case(tmp_path / "c.toml")
    assert [g.J for g in a.gfm] == [g.J for g in b.gfm] and a.network.n_bus == b.network.n_bus
    p.write_text(src + "\n[network]\nfile = " + line.split("=", 1)[1] + "\n")
    with pytest.raises(CaseError, match="give the network once") as e:
        load_case(p)
    assert "network.file" in str(e.value)


def unit_off_line(tmp_path, raw, bus, name="off.raw"):
    """ANDES's ``raw`` with the generator at ``bus`` set off-line (STAT, field 15 of a
    revision-32 generator record, to 0)."""
    lines = (ANDES_CASES / raw).read_text().splitlines()
    ends = [k for k, ln in enumerate(lines) if tokens(ln) == ["0"]]
    g0, g1 = ends[2] + 1, ends[3]                     # the generator section
    (k,) = [k for k in range(g0, g1) if tokens(lines[k])[0] == str(bus)]
    parts = lines[k].split(",")
    assert parts[14].strip() == "1"
    parts[14] = "0"
    lines[k] = ",".join(parts)
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def _ppc(net):
    """pypower's case of the network data (bus types as read: the off-line unit's bus PQ)."""
    nb, ng, nl = net.n_bus, net.gen_bus.size, net.f_bus.size
    bus = np.zeros((nb, 13))
    bus[:, [0, 1, 2, 3, 4, 5, 7, 8]] = np.c_[net.bus, net.bus_type, net.Pd, net.Qd, net.Gs,
                                             net.Bs, net.bus_Vm, net.bus_Va]
    bus[:, [6, 9, 10, 11, 12]] = [1, 1, 1, 1.5, 0.5]
    gen = np.zeros((ng, 21))
    gen[:, [0, 1, 5, 6, 7]] = np.c_[net.gen_bus, net.gen_Pg, net.gen_Vg, net.gen_mbase,
                                    net.gen_status]
    gen[:, [3, 4, 8]] = [9999, -9999, 9999]
    br = np.zeros((nl, 13))
    br[:, [0, 1, 2, 3, 4, 8, 9, 10]] = np.c_[net.f_bus, net.t_bus, net.r, net.x, net.b, net.tap,
                                             net.shift_deg, net.status]
    br[:, [11, 12]] = [-360, 360]
    return {"version": "2", "baseMVA": net.base_mva, "bus": bus, "gen": gen, "branch": br}


def _runpf(ppc):
    from pypower.api import ppoption, runpf

    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r, ok = runpf(ppc, ppoption(VERBOSE=0, OUT_ALL=0))
    return r, bool(ok)


@needs_andes
def test_an_off_line_unit_leaves_a_pq_bus_and_the_power_flow_of_andes_and_pypower(tmp_path):
    """ieee14 with bus 2's unit off-line (issue 37): bus 2 becomes PQ with a note, the unit
    is not a machine, and the power flow equals pypower's on the same data and ANDES's
    reading of the same file."""
    raw = unit_off_line(tmp_path, "ieee14/ieee14.raw", 2)
    net = read_network(raw)
    assert net.bus_type[net.index(2)] == 1
    assert any("taken as PQ" in n and n.endswith(": 2") for n in net.notes)
    case = replace(bare_case(net, 1), slack=Slack(bus=1, U=float(net.gen_Vg[0])))
    gens = machine_generators(case)
    assert 2 not in net.gen_bus[gens].tolist() and len(gens) == 3
    pf, idx = power_flow(case, gens)
    assert net.sh_f is None or not np.any(net.sh_f) and not np.any(net.sh_t)  # pypower's model
    r, ok = _runpf(_ppc(net))
    assert ok
    Vp = r["bus"][:, 7] * np.exp(1j * np.deg2rad(r["bus"][:, 8] - r["bus"][0, 8]))
    np.testing.assert_allclose(pf.V, Vp, atol=1e-8)
    andes.config_logger(stream_level=40)
    ss = andes.load(str(raw), setup=True, no_output=True, default_config=True)
    ss.PFlow.config.tol = 1e-10
    ss.PFlow.run()
    assert ss.PFlow.converged
    Va = ss.Bus.v.v * np.exp(1j * (ss.Bus.a.v - ss.Bus.a.v[0]))
    V = np.array([pf.V[idx[int(b)]] for b in ss.Bus.idx.v])
    np.testing.assert_allclose(np.abs(V), np.abs(Va), atol=1e-5)
    np.testing.assert_allclose(np.angle(V / Va), 0, atol=2e-5)


@needs_andes
def test_kundur_without_a_unit_has_no_constant_power_operating_point(tmp_path):
    """kundur with bus 2's 700 MW unit off-line: no constant-power power flow exists
    (pypower fails too, and ANDES converges only because its loads below 0.8 p.u. turn to
    impedances: with PQ.pq2z = 0 it fails). The error says how much of the load a
    continuation carries; pypower solves just below that fraction, not just above."""
    import re

    from typer.testing import CliRunner

    from energyfn.cli.app import app

    raw = unit_off_line(tmp_path, "kundur/kundur.raw", 2)
    r = CliRunner().invoke(app, ["case", "new", str(raw), "--out", str(tmp_path / "k.toml")])
    assert r.exit_code == 2 and "Traceback" not in r.output
    line = r.output.strip().splitlines()[-1]
    assert "off.raw" in line and ".toml" not in line and "continuation" in line, line
    lam = float(re.search(r"up to (\d+)%", line).group(1)) / 100
    ppc = _ppc(read_network(raw))
    assert not _runpf(ppc)[1]

    def scaled(s):
        p = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in ppc.items()}
        p["bus"][:, 2:4] *= s
        p["gen"][:, 1] *= s
        return p
    assert _runpf(scaled(lam - 0.01))[1] and not _runpf(scaled(lam + 0.02))[1]
    andes.config_logger(stream_level=40)
    ss = andes.load(str(raw), setup=True, no_output=True, default_config=True,
                    config_option=["PQ.pq2z=0"])
    ss.PFlow.run()
    assert not ss.PFlow.converged


def test_a_bus_left_without_branches_is_isolated(tmp_path):
    """A bus whose only branch is open and that carries nothing is taken as isolated (IDE =
    4), with a note; the power flow of the rest converges (the bus made it singular)."""
    buses = BUSES + ["4,'D',13.8,1,1,1,1,1.0,0.0"]
    br = ("1,2,'1',0.01,0.1,0.02,100,100,100,0,0,0,0,1,1,0,1,1.0\n"
          "2,3,'1',0.01,0.1,0.02,100,100,100,0,0,0,0,1,1,0,1,1.0\n"
          "3,4,'1',0.01,0.1,0.02,100,100,100,0,0,0,0,0,1,0,1,1.0")
    net = read_network(write_raw(tmp_path, 33, buses, br))
    assert net.bus.tolist() == [1, 2, 3]
    assert any("taken as isolated" in n and n.endswith(": 4") for n in net.notes)
    pf, _ = power_flow(bare_case(net, 1), [])
    assert pf.mismatch < 1e-10


def test_an_open_jumper_is_read_and_a_closed_one_refused(tmp_path):
    """A zero-impedance branch out of service (ST = 0) is common in PSS/E data and plays no
    part; in service it would be an infinite admittance and is refused by name."""
    ok = "1,2,'1',0.01,0.1,0.02,100,100,100,0,0,0,0,1,1,0,1,1.0"
    jumper = "2,3,'J',0.0,0.0,0.0,100,100,100,0,0,0,0,{st},1,0,1,1.0"
    link = "1,3,'1',0.01,0.1,0.02,100,100,100,0,0,0,0,1,1,0,1,1.0"
    net = read_network(write_raw(tmp_path, 33, BUSES, "\n".join([ok, jumper.format(st=0), link])))
    assert net.f_bus.size == 3 and net.status.tolist() == [1, 0, 1]
    assert net.circuits()[1] == "J"
    with pytest.raises(CaseError, match=r"field 5 \(X\).*zero-impedance branch"):
        read_network(write_raw(tmp_path, 33, BUSES, "\n".join([ok, jumper.format(st=1), link]),
                               name="u.raw"))


# --------------------------------------------------------------------------------------
# the classical reduction stated (every .dyr record accounted for) and damped (C24)
def _count_models(path) -> dict:
    """Records per model in a .dyr text, counted here with a regex (not by the reader)."""
    import re
    from collections import Counter

    return Counter(m.strip() for m in re.findall(r"'([A-Za-z0-9_ ]+)'", Path(path).read_text()))


@needs_andes
@pytest.mark.parametrize("name", ["kundur", "npcc"])
def test_case_new_lists_every_dyr_record_by_type_and_count(tmp_path, name):
    from typer.testing import CliRunner

    from energyfn.cli.app import app

    raw, dyr = FILES[name]
    out = tmp_path / "c.toml"
    r = CliRunner().invoke(app, ["case", "new", str(ANDES_CASES / raw), "--dyr",
                                 str(ANDES_CASES / dyr), "--out", str(out)])
    assert r.exit_code == 0, r.output
    n = _count_models(ANDES_CASES / dyr)
    text = out.read_text()
    head = [ln for ln in text.splitlines() if ln.startswith("#   - ")]
    warned = [ln for ln in r.output.splitlines() if ln.startswith("warning: ")]
    assert len(head) == len(warned) > 0
    assert f"({len(head)} assumptions recorded in the file)" in r.output
    assert "MATPOWER" not in text and f"PSS/E network {Path(raw).name}" in text
    notes = json.loads(CliRunner().invoke(app, ["info", str(out), "--json"]).output)["notes"]
    assert len(notes) > 0
    joined = "\n".join(notes)
    for model, k in n.items():           # each model named with its count
        assert f"{k} {model}" in joined, (model, k)
    kinds = {"EXDC2": "exciter", "IEEEX1": "exciter", "TGOV1": "governor", "Toggle": "event"}
    for model, kind in kinds.items():
        if model in n:
            line = next(x for x in notes if f"{n[model]} {model}" in x)
            assert "ignored" in line and kind in line
    assert any("GENROU" in x and "classical" in x and "T'd0" in x and "saturation" in x
               for x in notes)


def test_unknown_dyr_record_is_named_and_counted(tmp_path):
    p = tmp_path / "x.dyr"
    p.write_text(" 5 'GENCLS' 1 3.5 1.5 /\n 5 'FOOBAR' 1 1 2 3 /\n 6 'FOOBAR' 1 1 /\n"
                 " 5 'SEXS' 1 0.1 10 100 0.1 0 3 /\n")
    notes = []
    assert set(read_dyr(p, notes)) == {(5, "1")}
    assert any("2 FOOBAR records ignored: unknown record (lines 2, 3)" in x for x in notes)
    assert any("ignored 1 exciter (1 SEXS)" in x for x in notes)
    assert any("1 GENCLS record used as is" in x for x in notes)


def _damping_by_linearisation(V, xs, delta, xd1, xd2, Td2, xq1, Tq2, omega=1e-3):
    """D_d (p.u. per rad/s) of the damper circuits, without the closed form: the textbook
    subtransient machine (E'_q, E'_d held, X''q = X''d) behind x_s on an infinite bus,
    T''d0 dE''q/dt = E'q - E''q - (X'd - X''d) Id, T''q0 dE''d/dt = E'd - E''d + (X'q - X''q) Iq,
    E''q - x Id = V cos(delta), E''d + x Iq = V sin(delta), Pe = E''d Id + E''q Iq; the part
    of dPe/d(delta) at a slow frequency omega in phase with the speed j*omega*d(delta)."""
    x = xd2 + xs

    def cur(e, d):
        return (e[0] - V * np.cos(d)) / x, (V * np.sin(d) - e[1]) / x

    def f(e, d, ep):
        Id, Iq = cur(e, d)
        return np.array([(ep[0] - e[0] - (xd1 - xd2) * Id) / Td2,
                         (ep[1] - e[1] + (xq1 - xd2) * Iq) / Tq2])

    def pe(e, d):
        Id, Iq = cur(e, d)
        return e[1] * Id + e[0] * Iq

    e0 = np.array([1.1, 0.2])               # any subtransient EMF; the held E' balances it
    ep = e0 - f(e0, delta, np.zeros(2)) * np.array([Td2, Tq2])
    h = 1e-7
    A = np.column_stack([(f(e0 + h * u, delta, ep) - f(e0 - h * u, delta, ep)) / (2 * h)
                         for u in np.eye(2)])
    B = (f(e0, delta + h, ep) - f(e0, delta - h, ep)) / (2 * h)
    C = np.array([(pe(e0 + h * u, delta) - pe(e0 - h * u, delta)) / (2 * h) for u in np.eye(2)])
    G = C @ np.linalg.solve(1j * omega * np.eye(2) - A, B)
    return G.imag / omega


def test_damper_formula_against_a_linearised_subtransient_machine():
    from energyfn.network.dampers import damper_coefficient

    for V, xs, dl in ((1.0, 0.3, 0.9), (0.87, 0.1, 1.3), (1.05, 0.6, 0.4)):
        pars = dict(xd1=0.3, xd2=0.25, Td2=0.03, xq1=0.55, Tq2=0.05)
        ref = _damping_by_linearisation(V, xs, dl, **pars)
        got = damper_coefficient(V, xs, dl, 0.3, 0.25, 0.03, 0.55, 0.25, 0.05)
        assert ref > 0 and got == pytest.approx(ref, rel=1e-5)


def test_damper_damping_of_a_single_machine_by_hand(tmp_path):
    """GENROU at bus 2 (MBASE 200 MVA) on a line x = 0.2 (100 MVA) to the infinite bus
    (U = 1: no generator there): x_s = 0.2, V_s = 1 exactly; the closed form by hand, then
    D = 2 pi f D_d, from the system base to the machine base (x 100/200)."""
    from typer.testing import CliRunner

    from energyfn.cli.app import app

    buses = ["1,'A',230.0,3,1,1,1,1.0,0.0", "2,'B',230.0,2,1,1,1,1.0,5.0"]
    gen = "2,'1',50.0,0.0,99,-99,1.0,0,200.0,0,0.3,0,0,1,1,100,200,0,1,1.0"
    raw = write_raw(tmp_path, 33, buses, "1,2,'1',0.0,0.2,0.0,100,100,100,0,0,0,0,1,1,0,1,1.0",
                    gens=gen)
    dyr = tmp_path / "m.dyr"
    dyr.write_text(" 2 'GENROU' 1 8.0 0.03 0.4 0.05 6.5 0.0 1.8 1.7 0.3 0.55 0.25 0.06 0 0 /\n"
                   " 2 'EXDC2' 1 0.02 20 0.02 1 1 5.2 -4.16 1 0.83 0.0754 1.246 0 0 0 1 1 /\n")
    out = tmp_path / "c.toml"
    r = CliRunner().invoke(app, ["case", "new", str(raw), "--dyr", str(dyr), "--out", str(out)])
    assert r.exit_code == 0, r.output
    (m,) = json.loads(CliRunner().invoke(app, ["info", str(out), "--json"]).output)["machines"]
    # by hand, system base 100 MVA; the machine's reactances x 100/200
    V1, x, P = 1.0, 0.2, 0.5
    th = np.arcsin(P * x / V1)
    V2 = np.exp(1j * th)
    I = (V2 - V1) / (1j * x)
    dl = np.angle(V2 + 1j * 1.7 * 0.5 * I)
    xd1, xd2, xq1 = 0.15, 0.125, 0.275
    Dd = V1 ** 2 * ((xd1 - xd2) / (xd1 + x) ** 2 * 0.03 * np.sin(dl) ** 2
                    + (xq1 - xd2) / (xq1 + x) ** 2 * 0.05 * np.cos(dl) ** 2)
    assert m["D"] == pytest.approx(2 * np.pi * 60 * Dd * 100 / 200, rel=1e-5)
    assert "damping: dampers" in out.read_text() and "D = 0 (data) +" in out.read_text()
    r = CliRunner().invoke(app, ["case", "new", str(raw), "--dyr", str(dyr), "--damping",
                                 "D=1.5", "--out", str(out), "--force"])
    (m,) = json.loads(CliRunner().invoke(app, ["info", str(out), "--json"]).output)["machines"]
    assert r.exit_code == 0 and m["D"] == 1.5
    r = CliRunner().invoke(app, ["case", "new", str(raw), "--dyr", str(dyr), "--damping",
                                 "data", "--out", str(out), "--force"])
    (m,) = json.loads(CliRunner().invoke(app, ["info", str(out), "--json"]).output)["machines"]
    assert r.exit_code == 0 and m["D"] == 0 and "override" not in out.read_text()
    assert "(4 assumptions recorded" in r.output and r.output.count("warning:") == 4   # (the swing bus has no unit: noted)


@needs_andes
def test_wecc_loads_and_assess_gives_a_verdict_with_basis(tmp_path):
    """wecc (wecc.raw + wecc_full.dyr): undamped data (--damping data) has an unstable
    equilibrium (GENROU D = 0 but bus 3's D = 5); with the damper damping (the default) a
    bus fault cleared at 0.05 s is stable, proved by the certified post-fault run."""
    from typer.testing import CliRunner

    from energyfn.cli.app import app

    out = _new_case(tmp_path, "wecc/wecc.raw", "wecc/wecc_full.dyr", damping=None)
    r = CliRunner().invoke(app, ["assess", str(out), "--fault", "bus2", "--tc", "0.05"])
    assert r.exit_code == 0, r.output
    assert "verdict: stable" in r.output and "basis: certified" in r.output
    und = _new_case(tmp_path, "wecc/wecc.raw", "wecc/wecc_full.dyr", name="u.toml")
    r = CliRunner().invoke(app, ["assess", str(und), "--fault", "bus2", "--tc", "0.05"])
    assert r.exit_code == 2 and "not small-signal stable" in r.output
    r = CliRunner().invoke(app, ["case", "new", str(ANDES_CASES / "wecc/wecc.raw"), "--dyr",
                                 str(ANDES_CASES / "wecc/wecc_full.dyr"), "--slack", "machine",
                                 "--out", str(tmp_path / "m.toml")])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(app, ["assess", str(tmp_path / "m.toml"), "--fault", "bus2",
                                 "--tc", "0.05"])
    assert r.exit_code == 0 and "verdict: stable" in r.output and "certified" in r.output


def test_assumption_count_singular_and_plural(tmp_path):
    from typer.testing import CliRunner

    from energyfn.cli.app import app
    from helpers import MODELS

    for name, extra in (("case9.m", []), ("case9.m", ["--damping", "D=2"])):
        out = tmp_path / "c.toml"
        r = CliRunner().invoke(app, ["case", "new", str(MODELS / name), "--out", str(out),
                                     "--force"] + extra)
        assert r.exit_code == 0, r.output
        k = sum(ln.startswith("#   - ") for ln in out.read_text().splitlines())
        assert k == r.output.count("warning:") > 0
        assert f"({k} assumption{'s' if k != 1 else ''} recorded in the file)" in r.output
    assert "D = 2 (machine base) for all 2 machines" in out.read_text()


@needs_andes
def test_kundur_with_inverters_is_assessed_with_the_damper_damping(tmp_path):
    """GENROU D = 0 makes the machine a D = 0 'GFM' that the paper's Omega refuses beside a
    GFL; with the damper damping (the default) assess gives a verdict."""
    from typer.testing import CliRunner

    from energyfn.cli.app import app

    raw, dyr = (str(ANDES_CASES / f) for f in FILES["kundur"])
    for damping, rc in (("data", 2), ("dampers", 0)):
        out = tmp_path / f"{damping}.toml"
        r = CliRunner().invoke(app, ["case", "new", raw, "--dyr", dyr, "--gfm", "2", "--gfl",
                                     "3", "--damping", damping, "--out", str(out)])
        assert r.exit_code == 0, r.output
        r = CliRunner().invoke(app, ["assess", str(out), "--fault", "bus8", "--tc", "0.1",
                                     "--energy", "paper"])
        assert r.exit_code == rc and ("verdict:" in r.output) == (rc == 0), r.output


@needs_andes
def test_an_off_line_slack_unit_does_not_set_the_slack_voltage(tmp_path):
    """ieee14.raw with bus 1's unit off-line (STAT = 0): the infinite bus takes the bus's
    stored |V| (VM = 1.03 in the bus record), not the set-point of a unit that is not there
    (moved to 1.05 here)."""
    from typer.testing import CliRunner

    from energyfn.cli.app import app

    src = (ANDES_CASES / "ieee14" / "ieee14.raw").read_text().splitlines()
    k = next(i for i, ln in enumerate(src) if ln.strip().startswith("1,'1 ',"))
    fields = src[k].split(",")
    assert fields[14].strip() == "1"                 # STAT of a rev-32 generator record
    fields[6] = "1.0500"                             # a set-point that must not be used
    fields[14] = "0"
    src[k] = ",".join(fields)
    raw = tmp_path / "off.raw"
    raw.write_text("\n".join(src))
    out = tmp_path / "c.toml"
    r = CliRunner().invoke(app, ["case", "new", str(raw), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "\n[slack]" in out.read_text()
    slack = out.read_text().split("[slack]")[1]
    assert "\nU = 1.03\n" in slack, slack[:200]
