"""SymPy derivation from the paper's expanded formulas vs the CasADi Functions."""

import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

import energyfn
from energyfn.workflows.checks import check, compare, check_points
from energyfn.model.model import split_params
from helpers import write_case


def test_bundled_case_passes(model1):
    r = check(model1, points=40, fault="ug_sag")
    assert r.passed, [row for row in r.rows if not row.passed]
    names = {row.quantity for row in r.rows}
    assert {"f", "df/dx", "df/dp", "V", "grad V", "hess V", "Vdot exact", "Vdot paper",
            "Vdot exact - paper", "M(delta)", "V tef", "grad V tef", "Vdot tef"} <= names
    # the paper's V to round-off; the tef to its quadrature error (RAY_NODES vs 40 nodes)
    assert all(row.max_rel < (1e-9 if "tef" in row.quantity else 1e-12) for row in r.rows)


@pytest.mark.parametrize("gfl,gfm", [((), (3, 6)), ((2, 8), ()), ((5,), (11,)),
                                     ((2, 9, 13), (3, 6))], ids=str)
def test_random_small_systems_pass(tmp_path, gfl, gfm):
    case = energyfn.load_case(write_case(tmp_path, gfl_buses=gfl, gfm_buses=gfm))
    model = energyfn.build_model(case)
    sep = energyfn.find_sep(model)
    r = compare(model, sep, check_points(model, sep, 25, seed=len(gfl) + 7 * len(gfm)))
    assert r.passed, [row for row in r.rows if not row.passed]
    assert ("M(delta)" in {row.quantity for row in r.rows}) == bool(gfl)


def test_a_flipped_sign_is_caught(model1, sep1):
    """A copy of the CasADi dynamics with the sign of the GFM damping term flipped."""
    s = model1.sym
    n, m, N = model1.n, model1.m, model1.N
    pp = split_params(s.p, n, m)
    wM = s.x[N + n:]
    bump = ca.vertcat(ca.MX.zeros(2 * N - m, 1), 2 * pp["D"] * wM / pp["J"])
    xdot = s.xdot + bump
    ins = [s.x, s.p, s.iref, s.net]
    f_bad = ca.Function("f_bad", ins, [xdot])
    J_bad = ca.Function("J_bad", ins, [ca.jacobian(xdot, s.x)])
    ov = {"f": lambda x, p: np.asarray(f_bad(x, p, sep1.iref, sep1.net)),
          "df/dx": lambda x, p: np.asarray(J_bad(x, p, sep1.iref, sep1.net))}
    r = compare(model1, sep1, check_points(model1, sep1, 10), overrides=ov)
    bad = {row.quantity for row in r.rows if not row.passed}
    assert bad == {"f", "df/dx"}
    assert not r.passed


def test_cli_check_json_and_exit_code():
    from typer.testing import CliRunner

    from energyfn.cli.app import app

    res = CliRunner().invoke(app, ["check", "ieee9_mixed", "--points", "10", "--json"])
    assert res.exit_code == 0, res.output
    import json

    d = json.loads(res.output)
    assert d["passed"] and d["case"] == "ieee9_mixed" and len(d["rows"]) == 13


def test_import_energyfn_stays_free_of_sympy():
    out = subprocess.run([sys.executable, "-c", "import sys, energyfn; "
                          "print('sympy' in sys.modules, 'matplotlib' in sys.modules)"],
                         capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"]
