"""Scale benchmark: every step a user waits for, over n + m = 4 (bundled 14-bus), 9
(bundled 39-bus) and synthetic meshed grids of 10, 50, 100 (and 200 with --big) inverters.

Per size: model build, SEP, UEP search, dOmega NLP, V_cr (first call, and the memoised
second call), the energy CCT of a slack-voltage sag by first exit with the default criterion
(V_cr included: the whole energy method), the confirmation of that CCT, a 10 s simulation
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
    rows = [row("ieee14_mixed (4)", energyfn.load_case("ieee14_mixed", "case1")),
            row("ieee39_inverters (9)", energyfn.load_case("ieee39_inverters"))]
    with tempfile.TemporaryDirectory() as d:
        for N in sizes:
            rows.append(row(f"synthetic ({N})", energyfn.load_case(
                write_synthetic(Path(d) / f"s{N}", N))))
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
