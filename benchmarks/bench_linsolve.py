"""IDAS's linear solver by size: CasADi's sparse QR (the default), CSparse's sparse LU and
LAPACK's dense LU on the same runs (docs/method.md, Simulation; results in
docs/measurements.md, Simulation).

    python benchmarks/bench_linsolve.py [--grids ieee39_mixed,ieee118_mixed,synthetic200]
                                        [--big]  (adds activsg2000_mixed: minutes per run)

Each row: one fault (the first bus fault of the grid's list) cleared at 0.1 s, a 10 s run
(``energyfn.simulate``, t_end means t_end), timed warm (the integrator built by a first run,
then the median of 3) and cold (first run, integrator build included); the final states of
every solver are compared with the default's.

``--basin``: the same comparison for CVODES's linear solver in the exit point's basin test
(the reduced angle flow of C14, dense Jacobian), from three fault-on states of the grid's
first line trip, warm (each integrator built and called once first).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_certified import load_grid  # noqa: E402

SOLVERS = ("qr", "csparse", "lapacklu")


def main(argv=None):
    from energyfn.workflows.screen import contingency_list
    from energyfn.simulation.options import SimOptions
    from energyfn.simulation.scenario import scenario
    from energyfn.simulation.simulate import Simulator

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", default="ieee39_mixed,ieee118_mixed,synthetic50,synthetic200")
    ap.add_argument("--big", action="store_true")
    ap.add_argument("--basin", action="store_true", help="the basin test's CVODES instead")
    ap.add_argument("--t-end", type=float, default=10.0)
    a = ap.parse_args(argv)
    grids = a.grids.split(",") + (["activsg2000_mixed"] if a.big else [])
    if a.basin:
        return basin(grids)
    _header("grid", "states", "solver", "cold (s)", "warm median of 3 (s)",
            "max state difference to qr")
    for g, case, model in _models(grids):
        cont = contingency_list(case, "bus-faults")[0][0]
        sc = scenario(model, cont.fault)
        ref = None
        for ls in SOLVERS:
            sim = Simulator(model, options=SimOptions(extend=1.0, linear_solver=ls))
            t0 = time.perf_counter()
            tr = sim.run(sc, 0.1, a.t_end, with_energy=False)
            cold = time.perf_counter() - t0
            warm = []
            for _ in range(3 if model.N < 300 else 1):
                t0 = time.perf_counter()
                tr = sim.run(sc, 0.1, a.t_end, with_energy=False)
                warm.append(time.perf_counter() - t0)
            x = tr.x[-1]
            ref = x if ref is None else ref
            print(f"| {g} | {model.nx} | {ls} | {cold:.2f} | {statistics.median(warm):.2f} | "
                  f"{np.max(np.abs(x - ref)):.1e} |", flush=True)


def _header(*cols):
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))


def _models(grids):
    """(name, case, model) per grid, on one thread, case files in a temporary folder."""
    import energyfn
    from energyfn.threads import limit

    with limit(1), tempfile.TemporaryDirectory() as d:
        for g in grids:
            case = load_grid(g, Path(d))
            yield g, case, energyfn.build_model(case)


def basin(grids):
    import casadi as ca

    from energyfn.analysis.energy import energy_function
    from energyfn.verdict.exitpoint import _angle_flow
    from energyfn.verdict.faulton import fault_on
    from energyfn.workflows.screen import contingency_list
    from energyfn.simulation.scenario import scenario
    from energyfn.simulation.simulate import Simulator

    _header("grid", "angles", "solver", "s per basin test", "steps",
            "max end-point difference to qr")
    for g, case, model in _models(grids):
        sim = Simulator(model)
        cont = contingency_list(case, "line-trips")[0][0]
        sc = scenario(model, cont.fault)
        fo = fault_on(sim, sc, energy_function(model, sc.sep_post), 0.15)
        starts = [fo.x[k, :model.N] for k in (50, 100, 150) if k < fo.t.size]
        sep = sc.sep_post
        pv = np.concatenate([[1.0], sep.p, sep.iref, sep.net])
        oracle = _angle_flow(model)[2].oracle()
        ref = None
        for ls in SOLVERS:
            G = ca.integrator("basin", "cvodes", oracle, 0.0, [1.0],
                              {"abstol": 1e-7, "reltol": 1e-5, "max_num_steps": 20000,
                               "linear_solver": ls})
            G(x0=starts[0], p=pv)
            t0 = time.perf_counter()
            ends = [np.asarray(G(x0=x, p=pv)["xf"])[:, -1] for x in starts]
            dt = (time.perf_counter() - t0) / len(starts)
            ref = ends if ref is None else ref
            diff = max(np.max(np.abs(e - r)) for e, r in zip(ends, ref))
            print(f"| {g} | {model.N} | {ls} | {dt:.3f} | {G.stats()['nsteps']} | "
                  f"{diff:.1e} |", flush=True)


if __name__ == "__main__":
    main()
