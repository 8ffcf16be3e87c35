"""Bad input, round 2 (issue: robustness): each gives exit 2, one line 'energyfn: error:'
naming the file / field / value, no traceback, nothing half-written."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from energyfn.cli import app
from helpers import MODELS

runner = CliRunner()


def _fails(args, *needles):
    r = runner.invoke(app, args)
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("energyfn: error:"), r.output
    assert "Traceback" not in r.output
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def _case(tmp_path, text: str, name="c.toml") -> str:
    src = (MODELS / "ieee14_mixed.toml").read_text()
    src = src.replace('network = "case14.m"', f'network = "{MODELS / "case14.m"}"')
    p = tmp_path / name
    p.write_text(text(src))
    return str(p)


def test_unknown_keys_are_refused_with_the_closest_name(tmp_path):
    typo = _case(tmp_path, lambda s: s.replace("KP = 0.2", "Kp = 0.2", 1))
    _fails(["sep", typo], "gfl[0].Kp", "did you mean 'KP'")
    section = _case(tmp_path, lambda s: s + "\n[machine]\nH = 4\n", "d.toml")
    _fails(["sep", section], "machine", "did you mean 'machines'")


def _matpower(tmp_path, edit) -> str:
    p = tmp_path / "net.m"
    p.write_text(edit((MODELS / "case14.m").read_text()))
    return str(p)


def test_bad_matpower_data(tmp_path):
    t7 = _matpower(tmp_path, lambda s: s.replace("\t2\t2\t21.7", "\t2\t7\t21.7", 1))
    _fails(["sep", t7, "--gfm", "2"], "BUS_TYPE", "got 7")
    neg = _matpower(tmp_path, lambda s: s.replace("\t1\t2\t0.01938", "\t1\t2\t-0.01938", 1))
    _fails(["sep", neg, "--gfm", "2"], "BR_R", "negative resistance")
    cut = _matpower(tmp_path, lambda s: s[:3000])
    line = _fails(["sep", cut, "--gfm", "2"], "incomplete")
    assert "AttributeError" not in line and "CaseFrames" not in line


def test_options_that_would_be_ignored(tmp_path):
    _fails(["sep", "ieee14_mixed", "--gfm", "3"], "bare MATPOWER")
    _fails(["sep", str(MODELS / "case14.m"), "--gfm", "5"], "no in-service generator", "5")
    _fails(["sep", "ieee14_mixed", "--set", "sg.H=5"], "no synchronous machines")
    _fails(["optimize", "ieee14_mixed", "--objective", "max-cct", "--vary", "gfm.D",
            "--bounds", "gfl.KP=0.1:1", "--no-verify"], "gfl.KP", "not a varied")
    _fails(["optimize", "ieee14_mixed", "--objective", "max-mu", "--tc", "0.07",
            "--constraint", "mu>=abc"], "mu>=abc")
    _fails(["validate", "ieee14_mixed", "--faults", "", "--tc-range", "0.05:0.06:0.01"],
           "--faults")
    over = tmp_path / "o.toml"
    src = (MODELS / "ieee39_mixed.toml").read_text().replace(
        'network = "case39.m"', f'network = "{MODELS / "case39.m"}"')
    assert "[[machines.override]]\nbus = 39\n" in src
    over.write_text(src.replace("[[machines.override]]\nbus = 39\n",
                                "[[machines.override]]\nbus = 4\n"))
    _fails(["sep", str(over)], "machines.override[0].bus", "got 4")


def test_case_new_does_not_overwrite(tmp_path):
    out = tmp_path / "c.toml"
    out.write_text("# mine\n")
    _fails(["case", "new", str(MODELS / "case39.m"), "--gfm", "30", "--out", str(out)],
           "exists", "--force")
    assert out.read_text() == "# mine\n"
    r = runner.invoke(app, ["case", "new", str(MODELS / "case39.m"), "--gfm", "30", "--out",
                            str(out), "--force"])
    assert r.exit_code == 0 and "[[gfm]]" in out.read_text()


def test_outputs_that_cannot_be_written(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    _fails(["screen", "ieee14_mixed", "--contingencies", "bus4_fault", "--tc", "0.07",
            "--out", str(f)], str(f), "not a folder")
    _fails(["simulate", "ieee14_mixed", "--fault", "ug_sag", "--tc", "0.07", "--out",
            str(f / "t.csv")], "t.csv")
    _fails(["study", "paper", "--out", str(f / "study")], "study")
    _fails(["case", "new", str(MODELS / "case39.m"), "--gfm", "30", "--out",
            str(tmp_path / ("x" * 300 + ".toml"))], "longer than 255")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]      # nothing half-written


def test_corrupted_store_on_resume(tmp_path):
    out = tmp_path / "s"
    args = ["screen", "ieee14_mixed", "--contingencies", "bus4_fault", "--tc", "0.07",
            "--out", str(out)]
    assert runner.invoke(app, args).exit_code == 0
    import sqlite3

    db = sqlite3.connect(out / "results.sqlite")
    db.execute("UPDATE results SET row = '{not json'")
    db.commit()
    db.close()
    _fails(args + ["--resume"], "not valid JSON")
    (out / "results.sqlite").write_bytes(b"garbage" * 100)
    _fails(args + ["--resume"], "not a readable screen store")


def test_stdout_that_cannot_take_the_output():
    """/dev/full (and a closed stdout): one line on stderr, exit 2."""
    with open("/dev/full", "w") as full:
        r = subprocess.run([sys.executable, "-m", "energyfn", "sep", "ieee14_mixed"],
                           stdout=full, stderr=subprocess.PIPE, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().startswith("energyfn: error: cannot write the output")
    r = subprocess.run([sys.executable, "-m", "energyfn", "sep", "ieee14_mixed"],
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                       close_fds=True, preexec_fn=lambda: __import__("os").close(1))
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_absurd_times_end_cleanly():
    """--tc 1e6: the fault-on run stops at the slip (no raw IDAS error); --t-end 1e9: the
    horizon's chunks are made as they are integrated (no list of 1e8 chunks)."""
    r = runner.invoke(app, ["simulate", "ieee14_mixed", "--fault", "ug_sag", "--tc", "1e6",
                            "--t-end", "2e6", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["outcome"] == "pole_slip" and d["V_tc"] is None and "IDA" not in d["message"]
    from energyfn.simulate import SimOptions, chunks

    g = chunks(1e9, SimOptions())
    assert next(g) == 0.5 and not isinstance(g, list)


def test_any_bus_fault_by_name_in_every_command():
    """The names screen gives contingencies work in every command; bad ones are named."""
    from energyfn.faults import BusFault
    from energyfn.simulate import resolve_fault

    import energyfn

    m = energyfn.build_model(energyfn.load_case("ieee14_mixed"))
    assert resolve_fault(m, "bus7") == BusFault(7, 0j, name="bus7")
    assert resolve_fault(m, "bus2") == BusFault(2, 0.01j, name="bus2")      # a GFL bus
    assert resolve_fault(m, "fault4_trip4-5") == BusFault(4, 0j, name="fault4_trip4-5",
                                                          trip=(4, 5))
    assert resolve_fault(m, "bus7:z=0.001+0.02j").z_f == complex(0.001, 0.02)
    for argv in (["cct", "ieee14_mixed", "--fault", "bus7", "--json"],
                 ["assess", "ieee14_mixed", "--fault", "fault4_trip4-5", "--tc", "0.05",
                  "--json"]):
        r = runner.invoke(app, argv)
        assert r.exit_code == 0, r.output
    _fails(["cct", "ieee14_mixed", "--fault", "bus3"], "not assessable")
    _fails(["cct", "ieee14_mixed", "--fault", "bus99"], "no bus 99")
    _fails(["cct", "ieee14_mixed", "--fault", "fault4_trip7-8"], "an end of the tripped")
    _fails(["cct", "ieee14_mixed", "--fault", "bus7:z=abc"], "complex impedance")
    _fails(["cct", "ieee14_mixed", "--fault", "nope"], "busN")


def test_written_files_take_the_umask_not_0600(tmp_path):
    """Atomic writes go through a temporary file (mkstemp: 0600); the result has the mode a
    plain open() would give it."""
    import os

    from energyfn.outputs import write_text

    mask = os.umask(0o022)
    try:
        write_text(tmp_path / "a.txt", "x")
        assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644
    finally:
        os.umask(mask)


# --- round 3: .raw/.m data ---
try:
    import andes
    ANDES_CASES = Path(andes.__file__).parent / "cases"
except ImportError:          # optional peer
    ANDES_CASES = None
needs_andes = pytest.mark.skipif(ANDES_CASES is None, reason="ANDES is not installed")


def _raw(tmp_path, edit, name="net.raw", src="ieee14/ieee14.raw") -> str:
    p = tmp_path / name
    p.write_text(edit((ANDES_CASES / src).read_text()))
    return str(p)


@needs_andes
def test_raw_without_end_of_bus_data(tmp_path):
    """The first load record repeats a bus: blamed on the missing '0 /', not on a section
    further down (it was 'vsc dc data, line 60')."""
    p = _raw(tmp_path, lambda s: s.replace(" 0 /End of Bus data, Begin Load data\n", ""))
    line = _fails(["sep", p], "net.raw", "bus data, line 18", "not terminated by '0 /'",
                  "line 5")
    assert "vsc" not in line


@needs_andes
def test_raw_records_of_the_wrong_size(tmp_path):
    """Records short of fields, or too long for their section: the count found against the
    count expected (ieee14's branch 1-5 cut to 4 fields; its transformer 4-7's impedance
    line to 1; the generators read as fixed shunts when a '0 /' is lost)."""
    def cut(s):
        lines = s.splitlines()
        k = next(k for k, ln in enumerate(lines) if ln.startswith("     1,      5,'1 '"))
        lines[k] = "     1,      5,'1 ', 5.40300E-2"
        return "\n".join(lines) + "\n"
    short = _raw(tmp_path, cut)
    _fails(["sep", short], "branch data, line 39", "has 4 fields, expected at least 5")
    xf = _raw(tmp_path, lambda s: s.replace(" 0.00000E+0, 2.09120E-1,   100.00\n",
                                            " 0.00000E+0\n", 1), "xf.raw")
    _fails(["sep", xf], "transformer data, line 56", "has 1 field, expected at least 2")
    lost = _raw(tmp_path, lambda s: s.replace(
        " 0 /End of Fixed shunt data, Begin Generator data\n", ""), "lost.raw")
    _fails(["sep", lost], "fixed shunt data, line 31", "has 20 fields", "at most 5")


@needs_andes
def test_raw_unit_status_and_bus_type(tmp_path):
    """An off-line unit at an inverter bus is refused; an in-service unit at a PQ bus
    (IDE = 1) is refused with the bus named (PSS/E gives a type-1 bus no generator boundary
    condition: energyfn does not guess whether the unit regulates)."""
    def off(s):
        return s.replace("1.03000,     0,   100.000, 0.00000E+0, 1.30000E-1, 0.00000E+0, "
                         "0.00000E+0,1.00000,1,", "1.03000,     0,   100.000, 0.00000E+0, "
                         "1.30000E-1, 0.00000E+0, 0.00000E+0,1.00000,0,", 1)
    p = _raw(tmp_path, off)
    assert "1.00000,0," in Path(p).read_text()
    _fails(["sep", p, "--gfm", "2"], "net.raw", "no in-service generator", "got 2")
    pq = _raw(tmp_path, lambda s: s.replace("     3,'BUS3        ',  69.0000,2,",
                                            "     3,'BUS3        ',  69.0000,1,"), "pq.raw")
    _fails(["sep", pq], "pq.raw", "bus 3 IDE", "PQ bus (type 1) with an in-service generator")


def test_matpower_branch_row_short_of_columns(tmp_path):
    p = _matpower(tmp_path, lambda s: s.replace("\t1\t2\t0.01938\t0.05917\t0.0528\t0\t0\t0\t0",
                                                "\t1\t2\t0.01938\t0.05917", 1))
    line = _fails(["sep", p, "--gfm", "2"], "net.m", "mpc.branch", "branch row 1 (line 65) "
                  "has 8 columns, expected at least 11")   # 13 - 5 removed
    assert "inhomogeneous" not in line


def test_absurd_load_gives_no_numpy_warning(tmp_path):
    """A load of 1e300 MW: a clear error naming the bus, no RuntimeWarning (overflow), no
    temporary case file in the message."""
    import warnings

    p = _matpower(tmp_path, lambda s: s.replace("\t2\t2\t21.7", "\t2\t2\t1e300", 1))
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        line = _fails(["sep", p, "--gfm", "3"], "net.m", "mpc.bus[2].PD", "out of range",
                      "got 1e+300")
    assert not [w for w in seen if issubclass(w.category, RuntimeWarning)]
    assert "_mixed.toml" not in line and "Warning" not in line
    if ANDES_CASES is not None:          # the same in a .raw, named by its record
        raw = _raw(tmp_path, lambda s: s.replace("21.700,    12.700", "1e300,    12.700", 1))
        _fails(["sep", raw], "net.raw", "load record at line 19, field 6 (PL)", "1e+300")


@needs_andes
def test_raw_generator_twice_without_a_repr(tmp_path):
    gen2 = next(ln for ln in (ANDES_CASES / "ieee14/ieee14.raw").read_text().splitlines()
                if ln.startswith("     2,'1 ',    40.000"))
    p = _raw(tmp_path, lambda s: s.replace(gen2, gen2 + "\n" + gen2, 1))
    line = _fails(["sep", p], "net.raw", "two generators at bus 2 with id 1",
                  "generator record at line 34")   # 3 + 14 + 1 + 11 + 2 + 2 + 1
    assert "'1'" not in line


def test_power_flow_overflow_is_an_error_not_a_warning():
    """The power flow's own guard (an injection from a case file, not the network data):
    two buses, x = 0.1, a 1e300 p.u. load; numpy warnings are turned into errors here."""
    import warnings

    import numpy as np

    from energyfn.errors import ConvergenceError
    from energyfn.powerflow import solve_power_flow

    Y = np.array([[-10j, 10j], [10j, -10j]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ConvergenceError, match="overflowed.*at bus 7"):
            solve_power_flow(Y, 0, np.array([], int), np.array([0, -1e300]), np.zeros(2),
                             np.ones(2), name="x.m", buses=np.array([3, 7]))
        pf = solve_power_flow(Y, 0, np.array([], int), np.array([0, -0.5]), np.zeros(2),
                              np.ones(2))
    # a normal solve raises no warning under "error"; bus 2's balance recomputed from Y by hand
    V = pf.V
    S2 = V[1] * np.conj(10j * V[0] - 10j * V[1])
    assert abs(S2 - (-0.5)) < 1e-9
