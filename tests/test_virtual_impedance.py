"""Virtual-impedance current limiting of GFM inverters (docs/method.md C22): the model against
the unreduced network with the virtual impedance as a series branch, solved with numpy;
non-binding limits change nothing; a binding one cuts the fault current and the CCT; bad
input."""

from dataclasses import replace

import numpy as np
import pytest

import energyfn
from energyfn.verdict.cct import cct_simulation
from energyfn.model.limits import with_mode
from energyfn.network.reduction import build_ybus
from energyfn.simulation.scenario import scenario
from energyfn.simulation.simulate import Simulator
from helpers import assert_non_binding, network_solution, write_case


def _vi(case, i_max, **kw):
    c = case.with_params({"gfm.i_max": i_max})
    return replace(c, gfm=tuple(replace(g, limiting="virtual_impedance", **kw) for g in c.gfm))


def test_virtual_impedance_equals_a_series_branch_in_the_unreduced_network(case1):
    """At a swing where both GFMs engage: Z_v,k = k_pv (|r_k| - i_th)(1/sigma + j), r_k the
    current with every GFM at its setpoint and k_pv = 1/(|Y~_kk| |1/sigma + j| i_max);
    the GFMs' currents, P_M and the GFLs' u_q equal the unreduced network with Z_v as a
    series branch behind each GFM's bus (a Norton source E/Z_v with shunt 1/Z_v), to 1e-10."""
    c = _vi(case1, [0.5, 0.9], vi_threshold=0.8, vi_xr=4.0)
    m = energyfn.build_model(c)
    sep = energyfn.find_sep(energyfn.build_model(case1))
    x = sep.x.copy()
    x[:m.N] += np.array([0.3, -0.2, 0.9, -0.5])
    Ytil = np.asarray(m.network.vector())      # reduced network: Y~_kk of each GFM
    from energyfn.network.reduction import unpack_network_vector
    Yt = unpack_network_vector(Ytil, m.n, m.m)["Y_Mt"]
    u0, i0, gfl, gfm = network_solution(c, x, sep.iref, [None, None])
    r = i0[gfm]
    imax, ith = np.array([0.5, 0.9]), 0.8 * np.array([0.5, 0.9])
    assert np.all(np.abs(r) > ith)
    zunit = 1 / 4.0 + 1j
    Zv = np.abs(r) - ith
    Zv = Zv / (np.abs(np.diag(Yt)) * abs(zunit) * imax) * zunit
    full = build_ybus(c)
    Y = full.Y.toarray().astype(complex)
    sl = int(full.alpha[-1])
    E = np.array([g.U for g in c.gfm]) * np.exp(1j * x[2:4])
    inj = np.zeros(Y.shape[0], complex)
    inj[gfl] = (sep.iref[:2] + 1j * sep.iref[2:]) * np.exp(1j * x[:2])
    for k in range(2):
        Y[gfm[k], gfm[k]] += 1 / Zv[k]
        inj[gfm[k]] += E[k] / Zv[k]
    free = np.array([b for b in range(Y.shape[0]) if b != sl])
    u = np.zeros(Y.shape[0], complex)
    u[sl] = c.slack.U
    u[free] = np.linalg.solve(Y[np.ix_(free, free)], inj[free] - Y[np.ix_(free, [sl])] @ u[[sl]])
    i_gfm = (E - u[gfm]) / Zv
    p = with_mode(m, m.p0, (True, True))
    out = m.outputs(x, p, sep.iref, m.net0)
    iM = np.asarray(out[4]).ravel() + 1j * np.asarray(out[5]).ravel()
    assert np.allclose(iM, i_gfm, atol=1e-10)
    assert np.allclose(np.asarray(out[3]).ravel(), (u[gfm] * np.conj(i_gfm)).real, atol=1e-10)
    assert np.allclose(np.asarray(out[1]).ravel(), (u[gfl] * np.exp(-1j * x[:2])).imag,
                       atol=1e-10)
    assert np.all(np.abs(i_gfm) < np.abs(r))                 # the impedance cuts the current
    marg = np.asarray(m.limiter(x, p, sep.iref, m.net0)[0]).ravel()
    assert np.allclose(marg, np.abs(r) - ith, atol=1e-10)


def test_virtual_impedance_non_binding_and_binding(case1, model1):
    """i_max = 100: the bus-4 run within 1e-9 of the unlimited one, the same verdict. At
    1.5x rated: the
    fault current far below the unlimited one's, and the simulated CCT below it."""
    quiet = energyfn.build_model(_vi(case1, 100.0))
    tr = assert_non_binding(model1, quiet)
    assert tr.extra["limiter"]["active"] == {"GFM1": [], "GFM2": []}
    vi = energyfn.build_model(_vi(case1, [0.795, 1.338]))
    sc = scenario(vi, "bus4_fault")
    tr = Simulator(vi).run(sc, 0.03, 3.0, with_energy=False)
    pk = tr.extra["limiter"]["peak_current"]
    free = Simulator(model1).run(scenario(model1, "bus4_fault"), 0.03, 3.0, with_energy=False)
    from energyfn.model.limits import peak_currents
    pk0 = peak_currents(model1, scenario(model1, "bus4_fault"), free)
    assert pk["GFM1"] < 0.2 * pk0["GFM1"] and pk["GFM2"] < 0.2 * pk0["GFM2"]
    assert pk["GFM1"] < 0.795 and pk["GFM2"] < 1.338          # at this t_c, below i_max
    c_free = cct_simulation(Simulator(model1), scenario(model1, "bus4_fault"), t_max=0.3)[0]
    c_vi = cct_simulation(Simulator(vi), sc, t_max=0.3)[0]
    assert c_vi < c_free - 0.01


def test_virtual_impedance_bad_input(tmp_path):
    from energyfn.cli.app import app
    from typer.testing import CliRunner

    run = CliRunner().invoke
    for body, what in (("limiting = \"virtual_impedance\"", "needs the GFM's current limit"),
                       ("i_max = 1.0\nlimiting = \"vi\"", "limiting must be one of"),
                       ("i_max = 1.0\nvi_threshold = 0.8", "needs limiting"),
                       ("i_max = 1.0\nlimiting = \"virtual_impedance\"\nvi_threshold = 1.2",
                        "vi_threshold must be in (0, 1)"),
                       ("i_max = 1.0\nlimiting = \"virtual_impedance\"\nvi_xr = 0",
                        "vi_xr")):
        p = write_case(tmp_path, gfm_buses=(3,))
        p.write_text(p.read_text().replace("D = 3.0", "D = 3.0\n" + body))
        r = run(app, ["info", str(p)])
        assert r.exit_code == 2 and what in r.output and "gfm[0]" in r.output, r.output
    p = write_case(tmp_path, gfm_buses=(3, 6))
    text = p.read_text().replace("D = 3.0", "D = 3.0\ni_max = 1.0")
    text = text.replace("D = 3.5", "D = 3.5\ni_max = 1.0\nlimiting = \"virtual_impedance\"")
    p.write_text(text)
    r = run(app, ["info", str(p)])
    assert r.exit_code == 2 and "same limiting" in r.output, r.output
    with pytest.raises(energyfn.errors.ParameterError, match="differ from the model"):
        m = energyfn.build_model(energyfn.load_case("ieee14_mixed").with_params(
            {"gfm.i_max": 2.0}))
        m.with_case(_vi(energyfn.load_case("ieee14_mixed"), 2.0))
