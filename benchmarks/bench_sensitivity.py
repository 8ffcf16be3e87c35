"""Sensitivities of the default energy verdict against central finite differences of
``assess`` on every bundled grid (docs/method.md C26; results in docs/measurements.md,
"Sensitivities of the energy verdict").

    python benchmarks/bench_sensitivity.py [--rows ieee14_mixed:bus4_fault,...] [--quick]

Per row (grid, fault, t_c, parameters): the time of one ``sensitivity`` call (warm model,
cold graph) and of one ``assess`` (energy alone), V_cr's source, and for every parameter
and quantity (V_cr, V(t_c), energy CCT, mu) the relative error of the exact derivative
against two central differences of ``assess`` recomputed from scratch at p +- h (new model,
SEPs, exit point, UEPs, trajectory):

* ``central``: (q(p + h) - q(p - h)) / 2h, h = 1e-2 |p|, the verdict as it is (its exit
  point bisected to 0.1 ms);
* ``slopes``: the median of the 8 difference quotients between 9 points evenly over
  p +- 1e-2 |p|, the exit point bisected to 1e-9 s. The verdict's 0.1 ms moves a pebs V_cr
  by up to dV/dt * 1e-4, and a pebs V_cr is piecewise smooth: the basin test's CVODES
  tolerance (rtol 1e-5) moves its exit point in small steps as p varies (on ieee39_mixed
  ug_sag a step of 1.2e-4 in V_cr = 24.18 next to p0); the median slope is that of the
  smooth pieces, which the exact derivative is.

A derivative counts as within where |exact - fd| <= 0.02 |fd| + 1e-6. Rows where a
parameter is not differentiable (said by the sensitivity) are counted apart.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import energyfn
from energyfn.design.params import design_params
from energyfn.design.sensitivity import sensitivity
from energyfn.network.machines import case_toml
from energyfn.threads import limit

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from helpers import MODELS, assessed_from_scratch  # noqa: E402  (the tests' own)
ROWS = [("ieee14_mixed", "ug_sag", 0.05, "gfm.D,gfl.KP,gfm.P"),
        ("ieee14_mixed", "bus4_fault", 0.05, "gfm.D,gfl.KP,gfm.P"),
        ("ieee9_mixed", "ug_sag", 0.05, "gfm.D,gfl.KP"),
        ("ieee39_inverters", "bus16_fault", 0.02, "gfm1.D,gfm2.D,gfl1.KP,gfl2.KP"),
        ("ieee39_mixed", "bus16", 0.1, "gfm.D,gfl.KP,sg.D,sg2.H"),
        ("ieee39_mixed", "ug_sag", 0.1, "gfm.D,gfl.KP,sg.D"),
        ("ieee39_mixed", "bus26_trip_26_29", 0.1, "gfm1.D,gfm2.D,gfl.KP"),
        ("case39_machine_slack", "bus16", 0.1, "gfm.D,gfl.KP,sg.D"),
        ("case39_machine_slack", "fault4_trip4-5", 0.1, "gfm1.D,gfm2.D,gfl.KP,gfm1.P"),
        ("ieee118_mixed", "ug_sag", 0.1, "gfm1.D,gfm2.D,gfl1.KP,gfl2.KP")]
QUANTITIES = ("V_cr", "V_tc", "t_exit", "mu")


def load(name: str, tmp: Path):
    if name == "case39_machine_slack":   # energyfn case new models/case39.m --gfm 30,32
        p = tmp / "c39s.toml"            # --gfl 33,34 --slack machine
        if not p.exists():
            p.write_text(case_toml(str(MODELS / "case39.m"), gfm=(30, 32), gfl=(33, 34),
                                   slack_kind="machine"))
        return energyfn.load_case(p)
    c = energyfn.load_case(name)
    return c.variant(c.default_variant) if c.default_variant else c


def row(case, fault, tc, keys):
    m = energyfn.build_model(case)
    energyfn.assess(m, fault, tc, confirm_mode="never")            # warm the model
    fresh = m.with_params({})                  # the same Functions, no verdict memo
    t0 = time.perf_counter()
    energyfn.assess(fresh, fault, tc, confirm_mode="never")
    t_assess = time.perf_counter() - t0
    t0 = time.perf_counter()
    s = sensitivity(m, fault, tc, keys.split(","))
    t_sens = time.perf_counter() - t0
    exact = {"V_cr": s.d_V_cr, "V_tc": s.d_V_tc, "t_exit": s.d_cct_energy, "mu": s.d_mu}
    vals = {d.name: d.value(m.p0) for d in design_params(m, s.params)}
    out = {}
    for label in ("central", "slopes"):
        errs, within, n, switched = [], 0, 0, 0
        for k in s.params:
            fd, same = _difference(case, fault, tc, k, vals[k], label, s.source)
            if not same:
                switched += 1
                continue
            for q in QUANTITIES:
                if fd[q] is None or exact[q][k] is None:
                    continue
                e = abs(exact[q][k] - fd[q])
                n += 1
                within += e <= 0.02 * abs(fd[q]) + 1e-6
                errs.append(e / max(abs(fd[q]), 1e-6))
        out[label] = (within, n, max(errs) if errs else float("nan"), switched)
    return s, t_sens, t_assess, out


def _difference(case, fault, tc, k, v, label, source):
    """{quantity: difference quotient or None}, and whether every point kept V_cr's
    source."""
    h = 1e-2 * abs(v)
    rel = np.array([1.0, -1.0]) if label == "central" else np.linspace(-1.0, 1.0, 9)
    tol = 1e-4 if label == "central" else 1e-9
    pts = [assessed_from_scratch(case.with_params({k: v + r * h}), fault, tc, tol) for r in rel]
    if any(src != source for _, src in pts):
        return {}, False
    fd = {}
    for q in QUANTITIES:
        ys = [a[q] for a, _ in pts]
        if any(y is None for y in ys):
            fd[q] = None
        elif label == "central":
            fd[q] = (ys[0] - ys[1]) / (2 * h)
        else:
            fd[q] = float(np.median(np.diff(ys) / np.diff(rel * h)))
    return fd, True


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", default=None, help="grid:fault,... (default: all)")
    ap.add_argument("--quick", action="store_true", help="leave ieee118_mixed out")
    a = ap.parse_args(argv)
    rows = ROWS
    if a.rows:
        want = set(a.rows.split(","))
        rows = [r for r in ROWS if f"{r[0]}:{r[1]}" in want]
    if a.quick:
        rows = [r for r in rows if r[0] != "ieee118_mixed"]
    print("| grid | fault | t_c | source | params | sensitivity (s) | assess (s) | "
          "central: within / max rel | slopes: within / max rel | not differentiable |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp, limit(1):
        for name, fault, tc, keys in rows:
            case = load(name, Path(tmp))
            s, ts, ta, out = row(case, fault, tc, keys)
            cells = []
            for label in ("central", "slopes"):
                w, n, mx, sw = out[label]
                cells.append(f"{w}/{n}, {mx:.2g}" + (f" ({sw} switched source)" if sw else ""))
            print(f"| {name} | {fault} | {tc} | {s.source} | {len(s.params)} | {ts:.2f} | "
                  f"{ta:.2f} | {cells[0]} | {cells[1]} | {len(s.not_differentiable)} |",
                  flush=True)


if __name__ == "__main__":
    main()
