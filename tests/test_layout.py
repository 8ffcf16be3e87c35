"""The model's layout (model/layout.py, issue 38 item 1): one object names every block of x,
p, iref, the SEP unknowns and the integrators' [T, p, iref, net]; no module outside it
writes index arithmetic, and a block added to it changes nothing the equations compute."""

import re
from pathlib import Path

import numpy as np
import pytest

import energyfn
from energyfn.model.layout import Layout
from energyfn.model.model import build_model, model_layout

PKG = Path(energyfn.__file__).resolve().parent

# a slice of a p / x / z-like vector (p, p0, pp, sep.p, sc.p_post, x, xr, z, zs, P, X, Z,
# iref, s) whose bounds compute offsets from the model's sizes with * or +
SLICE = re.compile(r"(?<![\w])(?:[A-Za-z_]\w*\.)*(?:p\w*|x\w*|z\w*|[PXZ]|iref|pp|s)"
                   r"\[([^\[\]]*)\]")
SIZES = re.compile(r"\b(n|m|N|M|nl|nr|nz|k0|k1|k2)\b|p0\.size")


def _arithmetic(index: str) -> bool:
    return ":" in index and bool(re.search(r"[*+]", index)) and bool(SIZES.search(index))


def layout_slices(line: str) -> list[str]:
    """The slices of ``line`` with layout arithmetic: in one index, a ':' and a '*' or '+'
    on a size (``tr.x[:stop, N + i]``, a row slice and a column, is not one)."""
    return [h.group(0) for h in SLICE.finditer(line)
            if any(_arithmetic(ix) for ix in h.group(1).split(","))]


def test_the_grep_catches_the_old_code():
    """Lines of the code before the layout (energy.py, simulate.py, model.py, exitpoint.py,
    equilibria.py) are caught; a slice with no layout arithmetic is not."""
    old = ["        D = sep.p[4 * n + 3 * m:4 * n + 4 * m]",
           "    KP = p[2 * n:3 * n]",
           "    rtp = [p[k0 + nl + j * nr:k0 + nl + (j + 1) * nr] for j in range(3)]",
           "        iref = P[1 + model.p0.size:1 + model.p0.size + 2 * n]",
           "    iref = z[N:N + 2 * n]",
           "        KP = sc.p_post[2 * n:3 * n]",
           "    dL, dM, wL, wM = x[:n], x[n:N], x[N:N + n], x[N + n:]"]
    for line in old:
        assert layout_slices(line), line
    for line in ["    e = x[:N] - ds", "    k = Yr[k, :]", "    out = p[L.param('gfm.D')]",
                 "    blk = X[a:a + K]", "    ax.plot(tr.x[:stop, i], tr.x[:stop, N + i])"]:
        assert not layout_slices(line), line


def test_no_layout_arithmetic_outside_layout_py():
    hits = []
    for f in sorted(PKG.rglob("*.py")):
        if f.relative_to(PKG).as_posix() == "model/layout.py":
            continue
        for i, line in enumerate(f.read_text().splitlines(), 1):
            hits += [f"{f.relative_to(PKG)}:{i}: {h}" for h in layout_slices(line)]
    assert not hits, hits


def test_blocks_where_table_i_puts_them():
    """2 GFL, 1 GFM, GFM 1 limited, GFL 2 riding through: offsets counted by hand from the
    order of docs/method.md (Table I, then C20's i_max, C21's i_max, k_q, v_th, the flags)."""
    L = Layout.build(2, 1, limited=(0,), ride_through=(1,))
    want = {"gfl.P": (0, 2), "gfl.Q": (2, 4), "gfl.KP": (4, 6), "gfl.KI": (6, 8),
            "gfm.P": (8, 9), "gfm.U": (9, 10), "gfm.J": (10, 11), "gfm.D": (11, 12),
            "slack.U": (12, 13), "gfm.i_max": (13, 14), "gfl.i_max": (14, 15),
            "gfl.k_q": (15, 16), "gfl.v_th": (16, 17), "gfm.limiting": (17, 18),
            "gfl.riding": (18, 19), "mode": (17, 19), "D": (11, 12), "U_g": (12, 13)}
    for name, (a, b) in want.items():
        assert L.param(name) == slice(a, b), name
    assert L.n_p == 19
    assert L.param_names[12:] == ("slack.U", "gfm1.i_max", "gfl2.i_max", "gfl2.k_q",
                                  "gfl2.v_th", "gfm1.limiting", "gfl2.riding")
    assert [L.state(k) for k in ("delta_L", "delta_M", "omega_L", "omega_M", "delta",
                                 "omega")] == [slice(0, 2), slice(2, 3), slice(3, 5),
                                               slice(5, 6), slice(0, 3), slice(3, 6)]
    assert L.state_names == ("delta_L1", "delta_L2", "delta_M1", "omega_L1", "omega_L2",
                             "omega_M1")
    P = np.arange(1 + 19 + 4 + 3, dtype=float)
    T, p, iref, net = L.unpack(P)
    assert T == 0 and list(p) == list(range(1, 20)) and list(iref) == [20, 21, 22, 23]
    assert list(net) == [24, 25, 26]
    assert np.array_equal(L.pack(T, p, iref, net), P)


def test_the_model_p_is_the_case_values(model1, case1):
    """p0 of ieee14_mixed case1 holds each device's value under its name."""
    for name, val in case1.param_values().items():
        assert model1.p0[model1.param_names.index(name)] == val
    assert model1.layout is not None and model1.p0.size == model1.layout.n_p


@pytest.fixture(scope="module")
def dummy_model(case1):
    """ieee14_mixed with a block of 2 entries (value 7, used by no equation) between the
    GFL and the GFM parameters: every later block moves by 2."""
    L = model_layout(case1).insert("dummy", 2, after="gfl.KI", default=7.0)
    return build_model(case1, L)


def test_a_dummy_block_moves_the_others(model1, dummy_model):
    k = model1.layout.param("gfm.P").start
    assert np.array_equal(dummy_model.p0, np.insert(model1.p0, k, [7.0, 7.0]))
    assert dummy_model.param_index("gfm.D") == [i + 2 for i in model1.param_index("gfm.D")]
    assert dummy_model.param_names[k:k + 2] == ("dummy1", "dummy2")


def test_a_dummy_block_changes_no_result(model1, sep1, dummy_model):
    """The SEP, V_cr (UEP) and the energy CCT of bus4_fault are those of the model without
    the block, to 1e-10 (the same equations, asked for their blocks by name)."""
    sep_d = energyfn.find_sep(dummy_model)
    assert np.max(np.abs(sep_d.x - sep1.x)) < 1e-10
    assert np.max(np.abs(sep_d.iref - sep1.iref)) < 1e-10
    ce = energyfn.critical_energy(model1, sep1, "uep", boundary=False)
    ce_d = energyfn.critical_energy(dummy_model, sep_d, "uep", boundary=False)
    assert ce.value > 0 and abs(ce_d.value - ce.value) < 1e-10
    r = energyfn.critical_clearing_time(model1, "bus4_fault", "energy", criterion="uep",
                                        confirm=False)
    r_d = energyfn.critical_clearing_time(dummy_model, "bus4_fault", "energy",
                                          criterion="uep", confirm=False)
    assert r.cct_energy is not None and r.cct_energy > 0
    assert abs(r_d.cct_energy - r.cct_energy) < 1e-10
    # the change moved the parameters: the old offsets read the wrong values now
    assert not np.array_equal(dummy_model.p0[model1.layout.param("gfm.D")],
                              model1.p0[model1.layout.param("gfm.D")])
