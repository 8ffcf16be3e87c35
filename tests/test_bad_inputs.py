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


# --- round 3: .dyr and case new ---
try:
    import andes
    ANDES_CASES = Path(andes.__file__).parent / "cases"
except ImportError:          # optional peer: the files are ANDES's
    ANDES_CASES = None
needs_andes = pytest.mark.skipif(ANDES_CASES is None, reason="ANDES is not installed")


def _kundur_dyr(tmp_path, edit) -> tuple[str, str]:
    """(kundur.raw, an edited copy of kundur_full.dyr)."""
    p = tmp_path / "k.dyr"
    p.write_text(edit((ANDES_CASES / "kundur" / "kundur_full.dyr").read_text()))
    return str(ANDES_CASES / "kundur" / "kundur.raw"), str(p)


@needs_andes
def test_a_short_genrou_record_names_its_line_and_counts(tmp_path):
    """GENROU has 14 values after IBUS 'GENROU' ID (PSS/E; ANDES's psse-dyr.yaml lists the
    same 14): one missing is reported as such, not as a shifted H = 0."""
    def short(s):       # bus 2's GENROU (line 10 of the file) loses its S(1.2)
        lines = s.splitlines()
        assert "'GENROU'" in lines[9] and lines[11].rstrip().endswith("0.0000    /")
        lines[11] = lines[11].replace("0.0000       0.0000    /", "0.0000    /")
        return "\n".join(lines)
    raw, dyr = _kundur_dyr(tmp_path, short)
    out = tmp_path / "c.toml"
    _fails(["case", "new", raw, "--dyr", dyr, "--out", str(out)], "k.dyr",
           "GENROU record at line 10: 13 values, expected 14")
    assert not out.exists()
    raw, bad = _kundur_dyr(tmp_path, lambda s: s.replace("6.5000", "6.5x", 1))
    _fails(["case", "new", raw, "--dyr", bad, "--out", str(out)], "GENROU record at line 1",
           "(H)", "not a number", "6.5x")


@needs_andes
def test_bad_damping_option_and_no_temporary_path(tmp_path):
    raw = str(ANDES_CASES / "kundur" / "kundur.raw")
    dyr = str(ANDES_CASES / "kundur" / "kundur_full.dyr")
    out = str(tmp_path / "c.toml")
    for bad in ("D=-1", "D=abc", "lots", "D=inf"):
        _fails(["case", "new", raw, "--dyr", dyr, "--damping", bad, "--out", out],
               "--damping", bad)
    _fails(["case", "new", raw, "--damping", "dampers", "--out", out], "--dyr")
    _fails(["case", "new", raw, "--no-machines", "--damping", "data", "--out", out],
           "--no-machines")
    # an error of the trial load (here: nothing to assess) names --out, not a temp dir
    import tempfile
    line = _fails(["case", "new", raw, "--no-machines", "--out", out], "at least one GFL or GFM",
                  out)
    assert tempfile.gettempdir() + "/tmp" not in line.replace(str(tmp_path), "")


@needs_andes
def test_genrou_values_the_damping_needs_are_checked(tmp_path):
    out = str(tmp_path / "c.toml")
    # bus 2's X''d (0.25, line 11) above its X'd (0.30): no damper estimate, named
    raw, dyr = _kundur_dyr(tmp_path, lambda s: s.replace("0.55000      0.25000",
                                                          "0.55000      0.35000", 2))
    _fails(["case", "new", raw, "--dyr", dyr, "--out", out], "X''d = 0.35 above X'd = 0.3",
           "bus 2 id 1", "--damping data")
    raw, neg = _kundur_dyr(tmp_path, lambda s: s.replace("0.30000E-01", "-0.30000E-01", 1))
    _fails(["case", "new", raw, "--dyr", neg, "--out", out], "GENROU.T''d0", "must be positive")
