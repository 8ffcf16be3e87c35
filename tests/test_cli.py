"""The command line, run in-process with typer's runner and once as a real subprocess."""

import json
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

import energyfn
from energyfn.cli.app import app

runner = CliRunner()


def test_sep_json_shape_and_values():
    r = runner.invoke(app, ["sep", "ieee14_mixed", "--variant", "case1", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert set(d) == {"case", "variant", "overrides", "states", "currents", "eigenvalues", "stable"}
    assert d["case"] == "ieee14_mixed" and d["variant"] == "case1" and d["stable"] is True
    assert list(d["states"]) == ["delta_L1", "delta_L2", "delta_M1", "delta_M2", "omega_L1",
                                 "omega_L2", "omega_M1", "omega_M2"]
    assert list(d["currents"]) == ["I_L1_d", "I_L1_q", "I_L2_d", "I_L2_q"]
    sep = energyfn.find_sep(energyfn.build_model(energyfn.load_case("ieee14_mixed", "case1")))
    assert np.allclose(list(d["states"].values()), sep.x)
    assert len(d["eigenvalues"]) == 8 and all(len(e) == 2 for e in d["eigenvalues"])


def test_set_override_changes_result():
    a = json.loads(runner.invoke(app, ["sep", "ieee14_mixed", "--json"]).output)
    b = json.loads(runner.invoke(app, ["sep", "ieee14_mixed", "--set", "gfm.P=1.0,1.0",
                                       "--json"]).output)
    c = json.loads(runner.invoke(app, ["sep", "ieee14_mixed", "--variant", "case2", "--json"]).output)
    assert a["states"] != b["states"]
    assert np.allclose(list(b["states"].values()), list(c["states"].values()))


def test_errors_are_clean():
    r = runner.invoke(app, ["sep", "no_such_case"])
    assert r.exit_code == 2 and "no_such_case" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["sep", "ieee14_mixed", "--set", "gfm.D=-1"])
    assert r.exit_code == 2 and "gfm[0].D" in r.output
    r = runner.invoke(app, ["sep", "ieee14_mixed", "--variant", "case9"])
    assert r.exit_code == 2 and "case9" in r.output


def test_console_script_table():
    r = subprocess.run([sys.executable, "-m", "energyfn.cli.app", "sep", "ieee14_mixed"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "delta_M2" in r.stdout and "small-signal stable" in r.stdout


def test_vcr_json_keys():
    r = runner.invoke(app, ["vcr", "ieee14_mixed", "--variant", "case1", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    for k in ("V_cr", "criterion", "V_uep", "uep", "uep_type", "V_boundary", "boundary_point",
              "active", "equilibria"):
        assert k in d
    assert d["criterion"] == "uep" and d["V_cr"] == d["V_uep"] and d["uep_type"] == 1
    assert d["active"] == "boundary" and d["V_boundary"] < d["V_uep"]
    assert set(d["equilibria"][0]) == {"states", "type", "V", "in_omega", "lambda_min"}
    r = runner.invoke(app, ["vcr", "ieee14_mixed", "--criterion", "min", "--json"])
    d2 = json.loads(r.output)
    assert d2["V_cr"] == d2["V_boundary"]


def test_ueps_exhaustive_json():
    r = runner.invoke(app, ["ueps", "ieee14_mixed", "--exhaustive", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert len(d["equilibria"]) == 16
    assert d["selected"]["type"] == 1 and d["selected"]["in_omega"]


def test_assess_cct_simulate_validate(tmp_path):
    r = runner.invoke(app, ["assess", "ieee14_mixed", "--fault", "ug_sag", "--tc", "0.05",
                            "--simulate", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    for k in ("case", "variant", "overrides", "fault", "t_clear", "criterion", "certified",
              "V_tc", "V_max", "V_cr", "mu", "t_exit", "exit_reason", "energy_verdict",
              "predicted", "basis", "confirmation", "simulated", "messages", "candidates"):
        assert k in d, k
    assert d["predicted"] == "stable" and d["simulated"] == "returned_to_sep"
    assert d["confirmation"]["certified"] is True and d["t_clear"] == 0.05
    assert np.isclose(d["mu"], (d["V_cr"] - d["V_tc"]) / d["V_cr"])
    assert d["V_max"] >= d["V_tc"] and d["t_exit"] > 0.05
    r = runner.invoke(app, ["cct", "ieee14_mixed", "--fault", "ug_sag", "--json"])
    d = json.loads(r.output)
    for k in ("cct_simulation", "cct_energy", "cct_confirmed", "ratio", "criterion", "V_cr",
              "V_cr_source", "exit_reason", "certified", "messages"):
        assert k in d, k
    # the confirmed CCT is a proof: below the simulated one (it may pass the energy CCT,
    # the CUEP's level: the proof is tried up to the exit point's, C14); the energy CCT
    # alone within 10 % either way
    assert 0 < d["cct_confirmed"] <= d["cct_simulation"]
    if d["cct_confirmed"] > d["cct_energy"]:
        assert d["V_cr_source"] == "cuep" and any("exceeds the energy CCT" in m
                                                  for m in d["messages"])
    assert abs(d["cct_energy"] / d["cct_simulation"] - 1) < 0.1
    assert np.isclose(d["ratio"], d["cct_energy"] / d["cct_simulation"])
    csv, png = tmp_path / "traj.csv", tmp_path / "fig.png"
    r = runner.invoke(app, ["simulate", "ieee14_mixed", "--fault", "bus4_fault", "--tc", "0.06",
                            "--formulation", "network", "--t-end", "2", "--out", str(csv),
                            "--plot", str(png)])
    assert r.exit_code == 0, r.output
    assert csv.stat().st_size > 1000 and png.read_bytes()[:4] == b"\x89PNG"
    r = runner.invoke(app, ["validate", "ieee14_mixed", "--faults", "ug_sag",
                            "--tc-range", "0.05:0.11:0.03", "--json"])
    d = json.loads(r.output)
    assert sum(d["counts"]["ug_sag"]["uep"].values()) == 3
    assert set(d["counts"]["ug_sag"]) == {"cuep", "pebs", "uep", "min", "pebs-cuep",
                                          d["default"]}
    assert "false_stable" in d
    r = runner.invoke(app, ["assess", "ieee14_mixed", "--fault", "nope", "--tc", "0.05"])
    assert r.exit_code == 2 and "nope" in r.output
    r = runner.invoke(app, ["validate", "ieee14_mixed", "--faults", "ug_sag", "--tc-range", "1:0:1"])
    assert r.exit_code == 2 and "tc-range" in r.output


def test_sensitivity_and_optimize_json():
    r = runner.invoke(app, ["sensitivity", "ieee14_mixed", "--fault", "ug_sag", "--tc", "0.07",
                            "--params", "gfm.D,gfl.KP", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    for k in ("mu", "d_mu", "d_V_cr", "d_V_tc", "d_cct_energy"):
        assert k in d
    assert list(d["d_mu"]) == ["gfm1.D", "gfm2.D", "gfl1.KP", "gfl2.KP"]
    r = runner.invoke(app, ["optimize", "ieee14_mixed", "--objective", "max-cct", "--fault",
                            "ug_sag", "--vary", "gfm.D", "--bounds", "gfm.D=0.5:10", "--json",
                            "--energy", "paper"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    for k in ("status", "objective", "params", "before", "after"):
        assert k in d
    assert (d["solver"], d["energy_function"], d["criterion"]) == ("ipopt", "paper", "uep")
    for k in ("mu", "V_cr", "cct_energy", "cct_simulation"):
        assert k in d["before"] and k in d["after"]
    assert d["after"]["cct_simulation"] >= d["before"]["cct_simulation"]
    # the default: the max-min on the verdict assess gives, checked by simulation per fault
    r = runner.invoke(app, ["optimize", "ieee14_mixed", "--objective", "max-cct", "--fault",
                            "ug_sag", "--fault", "bus4_fault", "--vary", "gfm.D",
                            "--bounds", "gfm.D=0.5:10", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert (d["solver"], d["energy_function"], d["criterion"]) == ("slp", "tef", "pebs-cuep")
    rows = d["verification"]["rows"]
    assert [x["fault"] for x in rows] == ["ug_sag", "bus4_fault"]
    assert d["objective"] == pytest.approx(min(x["value_after"] for x in rows))
    assert d["after"]["cct_simulation"] == min(x["simulated_after"] for x in rows)
    r = runner.invoke(app, ["optimize", "ieee14_mixed", "--objective", "max-cct",
                            "--bounds", "gfm.D=3"])
    assert r.exit_code == 2 and "bounds" in r.output


def test_version_help_cases_info():
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and "energyfn" in r.output and "casadi" in r.output
    r = runner.invoke(app, ["-h"])
    assert r.exit_code == 0 and "cases" in r.output and "--verbose" in r.output
    r = runner.invoke(app, ["cases", "--json"])
    d = json.loads(r.output)
    names = {c["name"]: c for c in d}
    assert {"ieee14_mixed", "ieee9_mixed", "ieee39_inverters"} <= set(names)
    assert (names["ieee39_inverters"]["n_gfl"], names["ieee39_inverters"]["n_gfm"]) == (4, 5)
    r = runner.invoke(app, ["info", "ieee14_mixed", "--json"])
    d = json.loads(r.output)
    keys = {p["key"]: p for p in d["parameters"]}
    assert keys["gfm2.D"]["value"] == 3.5 and keys["gfm2.D"]["bus"] == 3
    assert {f["name"] for f in d["faults"]} == {"ug_sag", "bus4_fault"}
    assert set(d["variants"]) == {"case1", "case2", "case3"}


def test_python_dash_m_and_piped_output_does_not_wrap():
    import subprocess
    import sys

    env = {"COLUMNS": "80", "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-m", "energyfn", "validate", "ieee14_mixed",
                          "--faults", "ug_sag", "--tc-range", "0.05,0.2"],
                         capture_output=True, text=True, env=env, check=True).stdout
    assert "conservative" in out and "…" not in out
    from energyfn.workflows.validate import DEFAULT_VERDICT

    row = [ln for ln in out.splitlines() if DEFAULT_VERDICT in ln]
    assert row and "ug_sag" in row[0]          # one whole row per line
    out = subprocess.run([sys.executable, "-m", "energyfn", "assess", "ieee14_mixed", "--fault",
                          "ug_sag", "--tc", "0.07"], capture_output=True, text=True, env=env,
                         check=True).stdout
    assert any("verdict: stable" in ln for ln in out.splitlines())


@pytest.mark.parametrize("argv,needle", [
    (["assess", "ieee14_mixed", "--fault", "ug_sag", "--tc", "-0.1"], "t_clear"),
    (["assess", "ieee14_mixed", "--fault", "ug_sag", "--tc", "nan"], "t_clear"),
    (["cct", "ieee14_mixed", "--fault", "ug_sag", "--tol", "0"], "tol"),
    (["cct", "ieee14_mixed", "--fault", "ug_sag", "--tol", "-1"], "tol"),
    (["simulate", "ieee14_mixed", "--fault", "ug_sag", "--tc", "0.05", "--t-end", "nan"], "t_end"),
    (["simulate", "ieee14_mixed", "--fault", "ug_sag", "--tc", "0.05", "--rtol", "-1"], "rtol"),
    (["validate", "ieee14_mixed", "--faults", "ug_sag", "--tc-range", "0:1:1e-10"], "100000"),
    (["sep", "ieee14_mixed", "--set", "gfm.D=3_0"], "not a number"),
    (["assess", "ieee14_mixed", "--fault", "ug_sag", "--tc", "0.05", "--criterion", "xx"],
     "criterion"),
])
def test_bad_input_gets_a_named_error(argv, needle):
    r = runner.invoke(app, argv)
    assert r.exit_code == 2, r.output
    assert needle in r.output and "Traceback" not in r.output


def test_bad_case_files_get_named_errors(tmp_path):
    from helpers import MODELS

    text = (MODELS / "ieee14_mixed.toml").read_text().replace(
        'network = "case14.m"', f'network = "{MODELS / "case14.m"}"')
    quoted = tmp_path / "quoted.toml"
    quoted.write_text(text.replace("D = 3.0", 'D = "3_0"', 1))
    r = runner.invoke(app, ["sep", str(quoted)])
    assert r.exit_code == 2 and "gfm[0].D" in r.output and "3_0" in r.output
    notm = tmp_path / "notm.toml"
    notm.write_text(text.replace(f'network = "{MODELS / "case14.m"}"', 'network = "/etc/passwd"'))
    r = runner.invoke(app, ["sep", str(notm)])
    assert r.exit_code == 2 and "not a MATPOWER case file" in r.output
    import energyfn

    m = energyfn.build_model(energyfn.load_case("ieee14_mixed"))
    with pytest.raises(energyfn.NetworkError, match="GFL2"):
        energyfn.simulate(m, energyfn.LineOutage(7, 8), 0.05)
    assert energyfn.simulate(m, "ug_sag", 0.05, 2.0).outcome == energyfn.Outcome.returned_to_sep


def _documented_keys(command):
    """The key list of ``command`` in docs/cli.md (the line '`command` — keys: ...')."""
    import re
    from helpers import MODELS

    text = (MODELS.parent / "docs" / "cli.md").read_text()
    m = re.search(rf"^`{command}` — keys: (.*?)\.\n", text, re.S | re.M)
    return set(re.findall(r"`(\w+)`", m.group(1)))


@pytest.mark.parametrize("argv,command", [
    (["assess", "ieee14_mixed", "--fault", "ug_sag", "--tc", "0.06", "--json"], "assess"),
    (["cct", "ieee9_mixed", "--fault", "bus7_fault", "--json"], "cct"),
    (["validate", "ieee9_mixed", "--faults", "bus7_fault", "--tc-range", "0.05,0.2",
      "--json"], "validate"),
    (["simulate", "ieee14_mixed", "--fault", "ug_sag", "--tc", "0.05", "--t-end", "1",
      "--json"], "simulate"),
    (["check", "ieee9_mixed", "--points", "5", "--json"], "check"),
    (["screen", "ieee9_mixed", "--contingencies", "bus7_fault", "--tc", "0.05", "--method",
      "simulation", "--out", "{tmp}/s", "--json"], "screen"),
    (["sensitivity", "ieee14_mixed", "--fault", "ug_sag", "--tc", "0.07", "--json"],
     "sensitivity"),
    (["optimize", "ieee14_mixed", "--objective", "max-margin", "--vary", "gfl.KP",
      "--no-verify", "--json"], "optimize"),
])
def test_json_keys_are_the_documented_ones(argv, command, tmp_path):
    r = runner.invoke(app, [a.replace("{tmp}", str(tmp_path)) for a in argv])
    assert r.exit_code == 0, r.output
    assert set(json.loads(r.output)) == _documented_keys(command)


def test_screen_json_with_no_exit_contingencies(tmp_path):
    """The README's screen example: contingencies with no level of their own (they never
    leave the basin: no exit point, no controlling UEP) give margin null with the reason
    and the verdict of their reference run, valid JSON, exit 0; the CSV has the basis
    column; faults read as text."""
    r = runner.invoke(app, ["screen", "ieee14_mixed", "--contingencies", "bus-faults",
                            "--tc", "0.07", "--out", str(tmp_path / "s"), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    rows = d["ranking"]
    none = [x for x in rows if x["margin"] is None]
    assert none and all(x["margin_note"] == "uncertified" and "closest-UEP" in x["reason"]
                        and x["basis_code"] == "simulation" for x in none)
    # their verdict is their reference run's outcome
    assert all(x["predicted"] == ("stable" if x["simulated"] == "returned_to_sep" else
                                  "unstable") for x in none)
    assert all(x["margin"] is None or np.isfinite(x["margin"]) for x in rows)
    assert all(x["basis"] for x in rows
               if x["predicted"] in ("stable", "unstable", "not_proved_stable"))
    assert all("BusFault(" not in x["fault"] for x in rows)
    head = (tmp_path / "s" / "ranking.csv").read_text().splitlines()[0].split(",")
    assert "basis" in head and "margin_note" in head


def test_screen_by_simulation_refuses_confirm(tmp_path):
    """--confirm N simulates the least secure rows of an energy screen: with --method
    simulation it is an error naming the option, exit 2, and no store is left behind."""
    r = runner.invoke(app, ["screen", "ieee9_mixed", "--contingencies", "bus7_fault", "--tc",
                            "0.05", "--method", "simulation", "--confirm", "2", "--out",
                            str(tmp_path / "s")])
    assert r.exit_code == 2 and "--confirm" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "s").exists()
    r = runner.invoke(app, ["screen", "ieee9_mixed", "--contingencies", "bus7_fault", "--tc",
                            "0.05", "--method", "simulated", "--out", str(tmp_path / "t")])
    assert r.exit_code == 2 and "simulated" in r.output and not (tmp_path / "t").exists()


def test_optimize_from_a_stored_screen(tmp_path):
    """The worst row of a screen by simulation is the fault optimised; the optimised grid is
    re-screened the same way and its least secure row named, marked in the set or not; a
    screen of another case, or faults given twice, are refused."""
    out = tmp_path / "scr"
    r = runner.invoke(app, ["screen", "ieee14_mixed", "--contingencies",
                            "fault4_trip4-5,fault2_trip2-3", "--cct", "--method", "simulation",
                            "--out", str(out)])
    assert r.exit_code == 0, r.output
    with (out / "ranking.csv").open() as fh:
        first = fh.read().splitlines()[1].split(",")[1]
    r = runner.invoke(app, ["optimize", "ieee14_mixed", "--objective", "max-cct",
                            "--from-screen", str(out), "--worst", "1", "--vary", "gfm.D",
                            "--bounds", "gfm.D=0.5:10", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["faults"] == [first]
    assert [x["fault"] for x in d["verification"]["rows"]] == [first]
    re = d["rescreen"]
    assert re["method"] == "simulation" and len(re["rows"]) == 1
    assert re["rows"][0]["in_set"] == (re["rows"][0]["contingency"] == first)
    for argv in (["ieee9_mixed", "--from-screen", str(out)],
                 ["ieee14_mixed", "--from-screen", str(out), "--fault", "ug_sag"],
                 ["ieee14_mixed", "--from-screen", str(tmp_path / "none")]):
        r = runner.invoke(app, ["optimize", *argv[:1], "--objective", "max-cct", *argv[1:]])
        assert r.exit_code == 2 and "Traceback" not in r.output, r.output
