"""The path-dependent terms of the transient energy function: ray approximation against
numerical integration along the fault-on trajectory (docs/method.md C18; results in
docs/measurements.md, C18).

    python benchmarks/bench_tef_path.py [--per 8]

The product's W uses the ray from the post-fault SEP (closed form for machines, Gauss-Legendre
in general). The numerical alternative integrates the potential along the actual path:
U_num(t) = U_ray(delta(0)) - int_0^t F(delta) . delta' dtau (trapezoid on the 1 ms samples of
the fault-on trajectory, F the post-fault accelerating terms), so W_num(t) = kinetic +
U_num(t). With criterion pebs the critical energy is the potential at the exit point, U_ray
or U_num at the same point; the energy CCT is the first t with W >= V_cr. Printed per grid:
max |W_num - W_ray| / V_cr up to the exit point, and the energy CCTs of both against the
simulated CCT.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_certified import load_grid, sample  # noqa: E402

GRIDS = ("ieee14_mixed", "ieee39_inverters", "ieee39_mixed", "case39_machines")


def numerical_path(E, fo):
    """W_num along the fault-on samples fo (post-fault energy, path integral by trapezoid)."""
    m = E.model
    N = m.N
    b = E.bound
    X = fo.x
    X0 = np.concatenate([X[:, :N], np.zeros_like(X[:, N:])], axis=1)
    f0 = m.many(m.f, X0, *b[1:])[0][:, N:, 0]
    from energyfn.analysis.energy import masses

    mass = masses(E.sep.p, m.n, m.m)
    F = mass * f0
    dd = np.diff(X[:, :N], axis=0)
    U0 = E.V(X0[0])                                    # ray from the SEP to delta(0)
    U = U0 - np.concatenate([[0.0], np.cumsum(0.5 * np.sum((F[1:] + F[:-1]) * dd, axis=1))])
    K = 0.5 * m.omega_b * np.sum(mass * X[:, N:] ** 2, axis=1)
    return K + U, U


def first_reach(t, W, V):
    k = np.nonzero(W >= V)[0]
    return None if k.size == 0 else float(t[k[0]])


def main(argv=None):
    import energyfn
    from energyfn.verdict.cct import cct_simulation
    from energyfn.analysis.energy import energy_function
    from energyfn.errors import EnergyfnError
    from energyfn.simulation.scenario import scenario
    from energyfn.simulation.simulate import Simulator
    from energyfn.verdict.analysis import analyse_fault

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per", type=int, default=6)
    ap.add_argument("--seed", type=int, default=20261215)
    ap.add_argument("--grids", default=",".join(GRIDS))
    a = ap.parse_args(argv)
    print("| grid | contingencies | max abs(W_num - W_ray)/V_cr: median | max | "
          "CCT ray / simulated: median | CCT numerical / simulated: median | optimistic "
          "ray | optimistic numerical |")
    print("|---|---|---|---|---|---|---|---|")
    for g in a.grids.split(","):
        with tempfile.TemporaryDirectory() as d:
            case = load_grid(g, Path(d))
            model = energyfn.build_model(case)
            sim = Simulator(model)
            conts, _ = sample(case, a.per, a.seed)
            dev, rr, rn, opt_r, opt_n = [], [], [], 0, 0
            for c in conts:
                try:
                    sc = scenario(model, c.fault)
                    E = energy_function(model, sc.sep_post, kind="tef")
                    fa = analyse_fault(sim, sc, E, "pebs")
                    cs = cct_simulation(sim, sc)[0]
                except EnergyfnError:
                    continue
                cu = fa.cuep
                if not fa.certified or fa.source != "pebs" or cu is None or not cs:
                    continue
                fo = fa.fault_on
                W_num, U_num = numerical_path(E, fo)
                k = int(np.searchsorted(fo.t, cu.t_exit_point))
                k = min(k, fo.t.size - 1)
                V_num = U_num[k]
                sl = slice(0, k + 1)
                dev.append(np.max(np.abs(W_num[sl] - fo.V[sl])) / fa.V_cr)
                t_r, t_n = fa.cct_energy, first_reach(fo.t, W_num, V_num)
                if t_r is not None:
                    rr.append(t_r / cs)
                    opt_r += t_r > cs + 1e-3
                if t_n is not None:
                    rn.append(t_n / cs)
                    opt_n += t_n > cs + 1e-3
            med = (lambda v: f"{np.median(v):.3f}" if v else "n/a")
            print(f"| {g} | {len(dev)} | {med(dev)} | "
                  f"{(max(dev) if dev else float('nan')):.3f} | {med(rr)} | {med(rn)} | "
                  f"{opt_r} | {opt_n} |")


if __name__ == "__main__":
    main()
