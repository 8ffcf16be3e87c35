"""The transient energy function (docs/method.md C18): zero and stationary at the SEP with a
positive-definite Hessian, dV/dt split exactly into damping and path terms, equal to the
textbook closed form (ray approximation) for machines only, and to the paper's V where that
one is exact (one GFM on an infinite bus)."""

import numpy as np
import pytest

import energyfn
from energyfn.analysis.energy import RAY_NODES, energy_function
from energyfn.network.machines import case_toml
from energyfn.network.reduction import build_ybus
from helpers import MODELS, write_smib


@pytest.fixture(scope="module")
def machines39(tmp_path_factory):
    """IEEE 39 with every generator but the slack (bus 31) a classical machine."""
    d = tmp_path_factory.mktemp("m39")
    p = d / "case39_machines.toml"
    p.write_text(case_toml(str(MODELS / "case39.m"), [], []))
    c = energyfn.load_case(p)
    return c, energyfn.build_model(c)


@pytest.mark.parametrize("name", ["ieee14_mixed", "ieee39_mixed", "ieee9_mixed"])
def test_zero_stationary_and_convex_at_the_sep(name):
    c = energyfn.load_case(name)
    if c.default_variant:
        c = c.variant(c.default_variant)
    m = energyfn.build_model(c)
    sep = energyfn.find_sep(m)
    E = energy_function(m, sep, kind="tef")
    assert E.V(sep.x) == 0.0
    g = np.asarray(E.fns.grad_V(sep.x, *E.bound)).ravel()
    assert np.max(np.abs(g)) < 1e-9
    assert np.linalg.eigvalsh(E.hess_V_delta(sep.delta))[0] > 0
    # the closed form -sym(dF/ddelta) of the curvature equals the Hessian of W
    assert E.sep_min_curvature == pytest.approx(np.linalg.eigvalsh(E.hess_V_delta(sep.delta))[0],
                                                rel=1e-8)
    # the paper's V is not stationary there (C4): the reason for this function
    P = energy_function(m, sep, kind="paper")
    assert np.max(np.abs(np.asarray(P.fns.grad_V(sep.x, *P.bound)))) > 1e-2


def test_hessian_at_the_sep_above_the_symbolic_size_is_the_stiffness():
    """Above HESSIAN_MAX_N devices the tef's Hessian at the SEP comes from one Jacobian of f
    (-sym(m o dF/ddelta), C18): it equals central differences of the AD gradient of the ray
    integral, taken here."""
    from energyfn.analysis.energy import HESSIAN_MAX_N

    m = energyfn.build_model(energyfn.load_case("ieee118_mixed"))
    assert m.N > HESSIAN_MAX_N
    sep = energyfn.find_sep(m)
    E = energy_function(m, sep, kind="tef")
    H = E.hess_V_delta(sep.delta)
    h, N = 1e-5, m.N
    fd = np.zeros((N, N))
    for i in range(N):
        x = np.zeros(2 * N)
        x[:N] = sep.delta
        x[i] += h
        gp = np.asarray(E.fns.grad_V(x, *E.bound)).ravel()[:N]
        x[i] -= 2 * h
        gm = np.asarray(E.fns.grad_V(x, *E.bound)).ravel()[:N]
        fd[:, i] = (gp - gm) / (2 * h)
    assert np.max(np.abs(H - fd)) < 1e-6 * np.max(np.abs(fd))
    assert np.allclose(H, H.T)


def test_vdot_is_damping_plus_path_and_matches_a_finite_difference():
    c = energyfn.load_case("ieee14_mixed")
    m = energyfn.build_model(c)
    sep = energyfn.find_sep(m)
    E = energy_function(m, sep, kind="tef")
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = sep.x + rng.normal(0, 0.3, sep.x.size)
        d = E.Vdot(x)
        assert d["exact"] == pytest.approx(d["damping"] + d["path"], abs=1e-9 * (1 + abs(d["exact"])))
        h = 1e-6
        f = m.eval_f(x, sep.p, sep.iref, sep.net)
        fd = (E.V(x + h * f) - E.V(x - h * f)) / (2 * h)
        assert d["exact"] == pytest.approx(fd, rel=1e-5, abs=1e-6)
    # without frequencies there is no damping and no path term
    x0 = np.concatenate([sep.delta + 0.2, np.zeros(m.N)])
    d = E.Vdot(x0)
    assert abs(d["damping"]) < 1e-12 and abs(d["path"]) < 1e-12


def _kron(c, m):
    """Y reduced to the machine internal nodes and the slack, by hand from the full Y-bus."""
    full = build_ybus(c)
    Y = full.Y.toarray()
    a = full.alpha
    keep = np.asarray(a)
    rest = np.array([k for k in range(Y.shape[0]) if k not in set(keep.tolist())])
    return Y[np.ix_(keep, keep)] - Y[np.ix_(keep, rest)] @ np.linalg.solve(
        Y[np.ix_(rest, rest)], Y[np.ix_(rest, keep)])


def test_machines_only_equals_the_textbook_tef(machines39):
    """Athay-Podmore-Virmani / Pai: W = sum M w^2/2 - sum (P_m - E^2 G_ii) (d - d^s)
    - sum_{i<j} C_ij (cos d_ij - cos d_ij^s) + sum_{i<j} D_ij (Dsum/Ddiff)(sin d_ij - sin d_ij^s)
    + infinite-bus terms, with C = E_i E_j B_ij, D = E_i E_j G_ij (ray approximation, closed
    form), built from a Kron reduction done here, not the model's network vector."""
    c, m = machines39
    assert m.n == 0 and m.m == 9
    sep = energyfn.find_sep(m)
    E = energy_function(m, sep, kind="tef")
    Yr = _kron(c, m)
    k = m.m
    G, B = Yr.real, Yr.imag
    Em = np.array([g.U for g in c.gfm])
    Pm = np.array([g.P for g in c.gfm])
    J = np.array([g.J for g in c.gfm])
    Ug = c.slack.U
    ob = m.omega_b
    ds = sep.delta
    rng = np.random.default_rng(11)
    for _ in range(6):
        d = ds + rng.uniform(-1.0, 1.0, k)
        w = rng.normal(0, 0.01, k)
        W = np.sum(ob * J / 2 * w ** 2) - np.sum((Pm - Em ** 2 * np.diag(G)[:k]) * (d - ds))
        for i in range(k):
            W += Em[i] * Ug * (G[i, k] * (np.sin(d[i]) - np.sin(ds[i]))
                               - B[i, k] * (np.cos(d[i]) - np.cos(ds[i])))
            for j in range(i + 1, k):
                dij, dsij = d[i] - d[j], ds[i] - ds[j]
                C, D = Em[i] * Em[j] * B[i, j], Em[i] * Em[j] * G[i, j]
                W -= C * (np.cos(dij) - np.cos(dsij))
                W += D * ((d[i] + d[j] - ds[i] - ds[j]) / (dij - dsij)) * (np.sin(dij) - np.sin(dsij))
        x = np.concatenate([d, w])
        assert E.V(x) == pytest.approx(W, abs=1e-8 * (1 + abs(W)))
    assert RAY_NODES >= 8


def test_one_gfm_on_an_infinite_bus_equals_the_paper_v(tmp_path):
    """There the paper's V is exact (path-independent, stationary): both functions agree."""
    c = energyfn.load_case(write_smib(tmp_path))
    m = energyfn.build_model(c)
    sep = energyfn.find_sep(m)
    T, P = energy_function(m, sep, kind="tef"), energy_function(m, sep, kind="paper")
    for dd, w in ((0.3, 0.0), (-1.2, 0.02), (2.0, -0.05)):
        x = np.array([sep.delta[0] + dd, w])
        assert T.V(x) == pytest.approx(P.V(x), abs=1e-10)


def test_unknown_energy_function_is_a_parameter_error():
    m = energyfn.build_model(energyfn.load_case("ieee9_mixed"))
    with pytest.raises(energyfn.ParameterError, match="unknown energy function 'pabs'"):
        energyfn.assess(m, "bus7_fault", 0.05, energy="pabs")


def test_v_cr_cache_is_keyed_on_the_energy_function():
    """The same SEP and criterion give each energy function its own V_cr (a shared cache
    served the paper's V_cr to the new function)."""
    m = energyfn.build_model(energyfn.load_case("ieee14_mixed"))
    sep = energyfn.find_sep(m)
    from energyfn.analysis.critical import critical_energy

    a = critical_energy(m, sep, energy=energy_function(m, sep, kind="paper"))
    b = critical_energy(m, sep, energy=energy_function(m, sep, kind="tef"))
    assert a.energy_function == "paper" and b.energy_function == "tef"
    assert b.V_uep == pytest.approx(energy_function(m, sep, kind="tef").V_delta(b.uep.delta))
    assert a.V_uep != pytest.approx(b.V_uep)


def test_energy_option_on_the_command_line(tmp_path):
    """--energy tef reaches the verdict (the JSON says which energy function was used)."""
    import json

    from typer.testing import CliRunner

    from energyfn.cli.app import app

    r = CliRunner().invoke(app, ["assess", "ieee9_mixed", "--fault", "bus7_fault", "--tc",
                                 "0.05", "--energy", "tef", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["energy_function"] == "tef" and d["certified"]
    r = CliRunner().invoke(app, ["cct", "ieee9_mixed", "--fault", "bus7_fault", "--energy",
                                 "pabs"])
    assert r.exit_code == 2 and "unknown energy function 'pabs'" in r.output
    case = energyfn.load_case("ieee9_mixed")
    res = energyfn.screen(case, "bus5,bus7", tmp_path / "s", t_clear=0.05, energy="tef",
                          prove=True)
    assert res.energy_function == "tef"
    assert all(row["V_cr"] is not None and row["reason"] is None for row in res.ranking.rows)
    # the kappa rule: a row with no level of its own (bus5) is simulated, not given the
    # closest UEP's level (C25)
    res = energyfn.screen(case, "bus5,bus7", tmp_path / "k", t_clear=0.05, energy="tef")
    assert res.energy_function == "tef"
    assert all(row["V_cr"] is not None or ("closest-UEP" in row["reason"] and
                                           row["basis_code"] == "simulation")
               for row in res.ranking.rows)


def test_api_defaults_are_the_command_line_default():
    from energyfn.conventions import ENERGY_FUNCTION

    m = energyfn.build_model(energyfn.load_case("ieee9_mixed"))
    sep = energyfn.find_sep(m)
    assert energy_function(m, sep).fns.kind == ENERGY_FUNCTION
    assert energyfn.assess(m, "bus7_fault", 0.05).energy_function == ENERGY_FUNCTION
    r = energyfn.critical_clearing_time(m, "bus7_fault", "energy", confirm=False)
    assert r.energy_function == ENERGY_FUNCTION


def test_uncertified_says_why_in_one_line(machines39):
    """The paper's V on the machines-only IEEE 39: V_cr <= 0, said in plain words; the tef
    certifies the same fault."""
    from energyfn.simulation.scenario import scenario
    from energyfn.simulation.simulate import Simulator
    from energyfn.verdict.analysis import analyse_fault

    _, m = machines39
    sim = Simulator(m)
    sc = scenario(m, "bus14")
    fp = analyse_fault(sim, sc, energy_function(m, sc.sep_post, kind="paper"), "pebs")
    assert not fp.certified and "\n" not in fp.reason
    assert "<= 0" in fp.reason and "paper's V" in fp.reason
    ft = analyse_fault(sim, sc, energy_function(m, sc.sep_post, kind="tef"), "pebs")
    assert ft.certified and ft.reason is None and ft.V_cr > 0
