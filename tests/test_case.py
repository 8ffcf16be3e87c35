"""Case files: the MATPOWER reader, TOML validation, variants and overrides."""

import math
import shutil

import numpy as np
import pytest

import energyfn
from energyfn.data.io.matpower import read_matpower
from energyfn.errors import CaseError, EnergyfnError, NetworkError
from helpers import MODELS, write_case


def test_matpower_case14_totals():
    net = read_matpower(MODELS / "case14.m")
    assert net.n_bus == 14
    assert net.bus.tolist() == list(range(1, 15))
    assert math.isclose(net.Pd.sum(), 259.0, abs_tol=1e-9)        # published IEEE 14 totals
    assert math.isclose(net.Qd.sum(), 73.5, abs_tol=1e-9)
    assert net.r.size == 20 and net.base_mva == 100
    assert np.count_nonzero(net.tap) == 3                          # 4-7, 4-9, 5-6 transformers
    assert net.Bs[8] == 19.0                                       # bus-9 shunt


def test_bundled_by_name_and_path_agree():
    a = energyfn.load_case("ieee14_mixed")
    b = energyfn.load_case(MODELS / "ieee14_mixed.toml")
    assert a.gfl == b.gfl and a.gfm == b.gfm
    assert [g.bus for g in a.gfl] == [2, 8] and [g.bus for g in a.gfm] == [6, 3]
    assert a.slack.bus == 1
    assert math.isclose(a.base.omega_b, 120 * math.pi)


def test_variants_and_overrides():
    c = energyfn.load_case("ieee14_mixed")
    c2 = c.variant("case2")
    assert [g.P for g in c2.gfm] == [1.0, 1.0] and [g.P for g in c2.gfl] == [0.5, 0.5]
    c3 = c.variant("case3")
    assert [g.P for g in c3.gfl] == [0.2, 0.2] and c3.variant_name == "case3"
    d = c.with_params({"gfm.D": [10, 10.5], "gfl2.KI": 30, "slack.U": 0.95})
    assert [g.D for g in d.gfm] == [10, 10.5]
    assert [g.KI for g in d.gfl] == [20, 30]
    assert d.slack.U == 0.95
    assert [g.D for g in c.gfm] == [3.0, 3.5]          # the original is untouched (frozen)
    assert set(c.faults) == {"ug_sag", "bus4_fault"}
    assert c.faults["bus4_fault"].bus == 4 and c.faults["bus4_fault"].z_f == 0
    assert c.faults["ug_sag"].U_fault == 0.0


def test_droop_maps_to_vsg(tmp_path):
    p = write_case(tmp_path, gfm_buses=(6,), gfm_kw={"J": None})
    text = p.read_text().replace("J = None\n", "").replace("D = 3.0\n", "kp = 0.05\nwc = 10.0\n")
    p.write_text(text)
    c = energyfn.load_case(p)
    # 1/J = kp*wc and D/J = wc (paper, Sec. II)
    assert math.isclose(1 / c.gfm[0].J, 0.05 * 10.0)
    assert math.isclose(c.gfm[0].D / c.gfm[0].J, 10.0)


@pytest.mark.parametrize("mutate, field, value", [
    (lambda s: s.replace("bus = 8\n", "bus = 99\n"), "gfl[1].bus", 99),
    (lambda s: s.replace("bus = 8\n", "bus = 2\n"), "gfl[1].bus", 2),
    (lambda s: s.replace("bus = 8\n", "bus = 1\n"), "gfl[1].bus", 1),
    (lambda s: s.replace("J = 1.5", "J = 0.0"), "gfm[1].J", 0.0),
    (lambda s: s.replace("J = 1.5", "J = -1.0"), "gfm[1].J", -1.0),
    (lambda s: s.replace("KI = 25.0", "KI = 0.0"), "gfl[1].KI", 0.0),
    (lambda s: s.replace("D = 3.5", "D = -0.1"), "gfm[1].D", -0.1),
    (lambda s: s.replace("S_base = 100.0", "S_base = 0.0"), "base.S_base", 0.0),
    (lambda s: s.replace("S_base = 100.0", "S_base = -5.0"), "base.S_base", -5.0),
    (lambda s: s.replace("KP = 0.25\n", ""), "gfl[1].KP", None),
    (lambda s: s.replace('network = "case14.m"\n', ""), "case.network", None),
    (lambda s: s.replace("bus = 4\n", "bus = 77\n"), "faults.bus4_fault.bus", 77),
    (lambda s: s.replace('"gfm.P" = [1.0, 1.0]', '"gfm.P" = [1.0]'), "variants.case2.params.gfm.P",
     [1.0]),
    (lambda s: s.replace('"gfm.P" = [1.0, 1.0]', '"gfm.X" = [1.0, 1.0]'), "variants.case2.params",
     "gfm.X"),
])
def test_bad_case_fields(tmp_path, mutate, field, value):
    shutil.copy(MODELS / "case14.m", tmp_path / "case14.m")
    src = (MODELS / "ieee14_mixed.toml").read_text()
    p = tmp_path / "bad.toml"
    p.write_text(mutate(src))
    with pytest.raises(CaseError) as ei:
        energyfn.load_case(p)
    msg = str(ei.value)
    assert str(p) in msg and field in msg
    assert ei.value.field == field
    if value is not None:
        assert repr(value) in msg


def test_malformed_toml(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("[case\nname = 1\n")
    with pytest.raises(CaseError, match="malformed TOML"):
        energyfn.load_case(p)


def test_malformed_matpower(tmp_path):
    m = tmp_path / "broken.m"
    m.write_text("function mpc = broken\nmpc.baseMVA = 100;\nmpc.bus = [ 1 3 0 0 ; oops ];\n")
    with pytest.raises(CaseError) as ei:
        read_matpower(m)
    assert str(m) in str(ei.value)


def test_duplicate_bus_in_matpower(tmp_path):
    text = (MODELS / "case14.m").read_text().replace("\t14\t1\t14.9", "\t13\t1\t14.9")
    m = tmp_path / "dup.m"
    m.write_text(text)
    with pytest.raises(CaseError) as ei:
        read_matpower(m)
    assert "duplicate bus" in str(ei.value) and "13" in str(ei.value)


def test_island_without_source(tmp_path):
    # take bus 14's two branches out of service: bus 14 (with its load) becomes an island
    text = (MODELS / "case14.m").read_text()
    text = text.replace("9\t14\t0.12711\t0.27038\t0\t0\t0\t0\t0\t0\t1",
                        "9\t14\t0.12711\t0.27038\t0\t0\t0\t0\t0\t0\t0")
    text = text.replace("13\t14\t0.17093\t0.34802\t0\t0\t0\t0\t0\t0\t1",
                        "13\t14\t0.17093\t0.34802\t0\t0\t0\t0\t0\t0\t0")
    m = tmp_path / "island.m"
    m.write_text(text)
    p = write_case(tmp_path, gfl_buses=(2,), gfm_buses=(3,), network=str(m))
    case = energyfn.load_case(p)
    with pytest.raises(NetworkError, match=r"island without source.*at buses 14: "):
        energyfn.build_model(case)


def test_unknown_param_key_is_energyfn_error():
    c = energyfn.load_case("ieee14_mixed")
    with pytest.raises(EnergyfnError):
        c.with_params({"gfm3.D": 1.0})
    with pytest.raises(EnergyfnError):
        c.with_params({"gfm.D": [1.0, -2.0]})
