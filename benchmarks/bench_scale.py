"""Scale benchmark: every step a user waits for, over the bundled real networks (14-bus: 4
inverters; 39-bus inverters only: 9; 39-bus with machines: 9 devices; 118-bus: 53 devices;
with --big ACTIVSg2000: 393 devices) and synthetic meshed grids of 10, 50, 100 (and 200
with --big) inverters.

Per size: model build, SEP, UEP search, dOmega NLP, V_cr by the closest UEP (first call,
and a call with every Function already built, as for a new SEP), the energy CCT of a
slack-voltage sag by first exit with the default criterion (pebs: its V_cr, the exit
point, included: the whole energy method), the confirmation of that CCT, a 10 s simulation
(first call including the integrator build, and warm), the CCT by simulation (bisection,
1 ms), and the peak resident memory of the process.

    python benchmarks/bench_scale.py [--sizes 10,50,100] [--big]
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import energyfn  # noqa: E402
from energyfn.cct import cct_confirmed, cct_simulation  # noqa: E402
from energyfn.critical import boundary_minimum, find_equilibria  # noqa: E402
from energyfn.energy import energy_function  # noqa: E402
from energyfn.simulate import Simulator, scenario  # noqa: E402
from energyfn.verdict import DEFAULT_CRITERION, analyse_fault  # noqa: E402
from synthetic import write_synthetic  # noqa: E402


def clock(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def row(label, case):
    from threadpoolctl import threadpool_limits

    r = {"case": label}
    with threadpool_limits(1):
        r["build"], model = clock(lambda: energyfn.build_model(case))
        r["SEP"], sep = clock(lambda: energyfn.find_sep(model))
        E = energy_function(model, sep)
        r["UEP search"], eqs = clock(lambda: find_equilibria(model, sep, energy=E))
        r["equilibria"] = len(eqs)
        r["dOmega"], _ = clock(lambda: boundary_minimum(model, sep, E))
        model.memo.clear()
        r["V_cr cold"], _ = clock(lambda: energyfn.critical_energy(model, sep))
        for k in [k for k in model.memo if isinstance(k, tuple) and k[0] == "critical_energy"]:
            del model.memo[k]                  # functions and maps stay built: a new SEP
        r["V_cr warm"], _ = clock(lambda: energyfn.critical_energy(model, sep))
        model.memo.clear()
        fault = energyfn.SlackVoltageSag(0.0)

        def energy_cct():
            sim = Simulator(model)
            sc = scenario(model, fault, sep)
            return sim, analyse_fault(sim, sc, energy_function(model, sc.sep_post),
                                      DEFAULT_CRITERION)

        r["energy CCT (all)"], (sim, fa) = clock(energy_cct)
        r["cct_energy"] = fa.cct_energy
        r["confirm CCT"], r["cct_confirmed"] = clock(lambda: cct_confirmed(sim, fa))
        sc = fa.scenario
        model.memo.clear()
        sim2 = Simulator(model)
        r["sim 10 s cold"], _ = clock(lambda: sim2.run(sc, 0.05, 10.0, with_energy=False))
        r["sim 10 s warm"], _ = clock(lambda: sim2.run(sc, 0.05, 10.0, with_energy=False))
        r["CCT by simulation"], (c, n, _) = clock(lambda: cct_simulation(sim2, sc))
        r["cct_simulation"], r["runs"] = c, n
    r["peak MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return r


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="10,50,100")
    ap.add_argument("--big", action="store_true", help="also 200 inverters")
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",") if s] + ([200] if a.big else [])
    real = [("ieee14_mixed", "case1"), ("ieee39_inverters", None), ("ieee39_mixed", None),
            ("ieee118_mixed", None)] + ([("activsg2000_mixed", None)] if a.big else [])
    rows = []
    for name, variant in real:
        case = energyfn.load_case(name, variant)
        rows.append(row(f"{name} ({case.n + case.m})", case))
        print(rows[-1], file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory() as d:
        for N in sizes:
            rows.append(row(f"synthetic ({N})", energyfn.load_case(
                write_synthetic(Path(d) / f"s{N}", N))))
            print(rows[-1], file=sys.stderr, flush=True)
    cols = ["build", "SEP", "UEP search", "dOmega", "V_cr cold", "V_cr warm",
            "energy CCT (all)", "confirm CCT", "sim 10 s cold", "sim 10 s warm",
            "CCT by simulation"]
    print("| case (inverters) | " + " | ".join(f"{c} (s)" for c in cols)
          + " | energy CCT / sim CCT | energy (all) vs sim CCT | peak MB |")
    print("|---|" + "---|" * (len(cols) + 3))
    for r in rows:
        ratio = (f"{r['cct_energy'] / r['cct_simulation']:.3f}"
                 if r["cct_energy"] and r["cct_simulation"] else "n/a")
        speed = f"{r['CCT by simulation'] / r['energy CCT (all)']:.2f}x"
        print(f"| {r['case']} | " + " | ".join(f"{r[c]:.3f}" for c in cols)
              + f" | {ratio} | {speed} | {r['peak MB']:.0f} |")


if __name__ == "__main__":
    main()
