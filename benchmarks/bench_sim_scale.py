"""Simulation at scale (issue: simulation of large grids near its floor): the synthetic
ACTIVSg200, ACTIVSg500 and ACTIVSg2000 grids with machines and inverters, a bolted fault
at a load bus cleared at 0.1 s, a 10 s run (results in docs/measurements.md, Simulation).

Per grid: every set-up step a user waits for (reading the case with its power flow, the
model build, the SEP, the post-fault scenario), the 10 s run cold (integrator build
included) and warm, IDAS's counts (steps, residual and Jacobian evaluations, linear-solver
set-ups), its own time in residuals and Jacobians (t_wall_daeF, t_wall_jacF), the rest
of the warm run (linear algebra and IDAS itself), and the issue's floor: IDAS's residual
and Jacobian time plus one dense LU of the state size per linear-solver set-up.

    python benchmarks/bench_sim_scale.py [--grids 200,500,2000] [--formulations reduced,network]

Each grid in both formulations (the Kron-reduced ODE and the sparse full-network DAE;
``energyfn simulate`` takes the faster by NETWORK_DENSITY), with the largest difference of
their final states. The floor is the reduced ODE's (its state size's dense LU).

ACTIVSg200/500 get inverters as ACTIVSg2000 has them (``models/activsg2000_mixed.toml``):
GFM at the largest 15 % of the generator buses by dispatch, GFL at the next 10 %, every
other generator a classical machine, the MATPOWER slack the infinite bus.
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def clock(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def case_path(size: int) -> Path:
    if size == 2000:
        return ROOT / "models" / "activsg2000_mixed.toml"
    from energyfn.data.io.matpower import read_matpower
    from energyfn.data.io.toml import generator_dispatch
    from energyfn.network.machines import case_toml

    m = ROOT / "models" / f"case_ACTIVSg{size}.m"
    net = read_matpower(m)
    slack = int(net.bus[np.flatnonzero(net.bus_type == 3)[0]])
    gb = sorted({int(b) for b, s in zip(net.gen_bus, net.gen_status) if s > 0} - {slack},
                key=lambda b: -generator_dispatch(net, b)[0])
    k1, k2 = int(0.15 * len(gb)), int(0.25 * len(gb))
    p = Path(tempfile.mkdtemp()) / f"activsg{size}_mixed.toml"
    p.write_text(case_toml(str(m), gb[:k1], gb[k1:k2]))
    return p


def load_bus(case) -> int:
    """The load bus of largest demand without a device (a fault there is assessable)."""
    net = case.network
    dev = {d.bus for d in (*case.gfl, *case.gfm)} | {g.terminal for g in case.gfm}
    order = np.argsort(-net.Pd)
    return next(int(net.bus[k]) for k in order
                if int(net.bus[k]) not in dev and int(net.bus[k]) != case.slack.bus)


class Counting:
    """Sums IDAS's statistics over every integrator call of a Simulator (either formulation)."""

    KEYS = ("nsteps", "nfevals", "n_call_jacF", "nlinsetups", "t_wall_daeF", "t_wall_jacF")

    def __init__(self, sim):
        self.sim, self.tot = sim, dict.fromkeys(self.KEYS, 0.0)
        if sim.formulation == "network":
            self._wrap_network(sim._dae)
            return
        orig = sim.integrate

        def integrate(x0, T, p, iref, net, K):
            out = orig(x0, T, p, iref, net, K)
            self.add(sim.reduced_integrator(K))
            return out

        sim.integrate = integrate

    def add(self, F):
        st = F.stats()
        for k in self.KEYS:
            self.tot[k] += float(st.get(k, 0.0))

    def _wrap_network(self, dae):
        orig, counting = dae._integrator, self

        def integrator(sim, K):
            fns = orig(sim, K)

            def call(**kw):
                out = fns[0](**kw)
                counting.add(fns[0])
                return out

            return (call,) + tuple(fns[1:])

        dae._integrator = integrator


def unit_costs(model, sc, reps: int = 20):
    """Seconds of one residual f, one Jacobian df/dx, one dense LU of nx."""
    import scipy.linalg as sla

    x, p, i, net = sc.sep_post.x, sc.p_post, sc.sep_post.iref, sc.net_post
    model.f(x, p, i, net)
    t_f = clock(lambda: [model.f(x, p, i, net) for _ in range(reps)])[0] / reps
    model.jac_x(x, p, i, net)
    t_j = clock(lambda: [model.jac_x(x, p, i, net) for _ in range(max(2, reps // 4))])[0] \
        / max(2, reps // 4)
    A = np.random.default_rng(0).standard_normal((model.nx, model.nx)) + model.nx * np.eye(model.nx)
    t_lu = clock(lambda: [sla.lu_factor(A) for _ in range(5)])[0] / 5
    return t_f, t_j, t_lu


def row(size: int, formulation: str) -> dict:
    from energyfn.threads import limit

    import energyfn
    from energyfn.simulation.options import SimOptions
    from energyfn.simulation.scenario import scenario
    from energyfn.simulation.simulate import Simulator

    r = {"grid": f"ACTIVSg{size}"}
    with limit(1):
        path = case_path(size)
        r["read + power flow"], case = clock(lambda: energyfn.load_case(path))
        r["build"], model = clock(lambda: energyfn.build_model(case))
        r["SEP"], _ = clock(lambda: energyfn.find_sep(model))
        bus = load_bus(case)
        r["fault"] = f"bus{bus}"
        r["scenario"], sc = clock(lambda: scenario(model, f"bus{bus}"))
        r["devices"], r["states"] = model.N, model.nx
        opts = SimOptions(extend=1.0)
        sim = Simulator(model, formulation, options=opts)
        r["formulation"] = sim.formulation
        cnt = Counting(sim)
        r["10 s cold"], tr = clock(lambda: sim.run(sc, 0.1, 10.0, with_energy=False))
        r["outcome"] = tr.outcome.value
        cold = dict(cnt.tot)
        cnt.tot = dict.fromkeys(Counting.KEYS, 0.0)
        r["10 s warm"], tr2 = clock(lambda: sim.run(sc, 0.1, 10.0, with_energy=False))
        r["x_end"] = tr2.x[-1]
        r.update({k: cnt.tot[k] for k in Counting.KEYS})
        t_lu = unit_costs(model, sc)[2]
        tot = cnt.tot
        r["residual (ms)"] = 1e3 * tot["t_wall_daeF"] / max(tot["nfevals"], 1)
        r["Jacobian (ms)"] = 1e3 * tot["t_wall_jacF"] / max(tot["n_call_jacF"], 1)
        r["dense LU (ms)"] = 1e3 * t_lu
        # the floor: these counts at IDAS's own residual and Jacobian costs, one
        # dense LU per linear-solver set-up, nothing else (no triangular solves, no IDAS)
        r["floor"] = tot["t_wall_daeF"] + tot["t_wall_jacF"] + tot["nlinsetups"] * t_lu
        r["rest"] = r["10 s warm"] - tot["t_wall_daeF"] - tot["t_wall_jacF"]
        r["linear solver"] = sim.opt.linear_solver
        del cold
    r["peak RSS (GB)"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    return r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grids", default="200,500,2000")
    ap.add_argument("--formulations", default="reduced,network",
                    help="reduced, network and/or auto (the default of energyfn simulate)")
    a = ap.parse_args(argv)
    cols = ("grid", "formulation", "devices", "states", "read + power flow", "build", "SEP",
            "scenario",
            "10 s cold", "10 s warm", "nsteps", "nfevals", "n_call_jacF", "nlinsetups",
            "t_wall_daeF", "t_wall_jacF", "rest", "residual (ms)", "Jacobian (ms)",
            "dense LU (ms)", "floor", "linear solver", "outcome", "peak RSS (GB)")
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for s in [int(v) for v in a.grids.split(",")]:
        ends = []
        for form in a.formulations.split(","):
            r = row(s, form)
            ends.append(r["x_end"])
            cells = [r[c] if isinstance(r[c], str) else (f"{r[c]:.0f}" if c.startswith("n")
                     or c in ("devices", "states") else f"{r[c]:.3g}") for c in cols]
            print("| " + " | ".join(cells) + " |", flush=True)
        if len(ends) > 1:
            print(f"(ACTIVSg{s}: final states of the formulations within "
                  f"{max(np.abs(e - ends[0]).max() for e in ends):.2g})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
