"""Scale benchmark: every step a user waits for, over the bundled real networks (14-bus: 4
inverters; 39-bus inverters only: 9; 39-bus with machines: 9 devices; 118-bus: 53 devices;
with --big ACTIVSg2000: 393 devices) and synthetic meshed grids of 10, 50, 100 (and 200
with --big) inverters.

Per size: model build, SEP, UEP search, dOmega NLP, V_cr by the closest UEP (first call,
and a call with every Function already built, as for a new SEP), the energy CCT of a
slack-voltage sag by first exit with the default criterion (pebs: its V_cr, the exit
point, included: the whole energy method), the confirmation of that CCT, a 10 s simulation
(first call including the integrator build, and warm), the CCT by simulation (search,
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
from energyfn.verdict.cct import cct_confirmed, cct_simulation  # noqa: E402
from energyfn.analysis.critical import boundary_minimum, find_equilibria  # noqa: E402
from energyfn.analysis.energy import energy_function  # noqa: E402
from energyfn.simulation.scenario import scenario  # noqa: E402
from energyfn.simulation.simulate import Simulator  # noqa: E402
from energyfn.conventions import DEFAULT_CRITERION  # noqa: E402
from energyfn.verdict.analysis import analyse_fault  # noqa: E402
from synthetic import write_synthetic  # noqa: E402


def clock(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def row(label, case, heavy_n=200):
    """One table row. Above ``heavy_n`` devices the separate UEP-search and dOmega timings
    and the second V_cr call are skipped (n/a): V_cr cold already contains the search."""
    from energyfn.threads import limit

    r = {"case": label}
    na = float("nan")
    with limit(1):
        r["build"], model = clock(lambda: energyfn.build_model(case))
        r["SEP"], sep = clock(lambda: energyfn.find_sep(model))
        light = model.N <= heavy_n
        E = energy_function(model, sep)
        r["UEP search"] = clock(lambda: find_equilibria(model, sep, energy=E))[0] if light else na
        r["dOmega"] = clock(lambda: boundary_minimum(model, sep, E))[0] if light else na
        model.memo.clear()
        r["V_cr cold"], ce = clock(lambda: energyfn.critical_energy(model, sep))
        r["V_cr (uep)"] = ce.value
        model.memo.pop("critical_energy", None)  # functions and maps stay built: a new SEP
        r["V_cr warm"] = clock(lambda: energyfn.critical_energy(model, sep))[0] if light else na
        model.memo.clear()
        fault = energyfn.SlackVoltageSag(0.0)

        def energy_cct():
            sim = Simulator(model)
            sc = scenario(model, fault, sep)
            return sim, analyse_fault(sim, sc, energy_function(model, sc.sep_post),
                                      DEFAULT_CRITERION)

        r["energy CCT (all)"], (sim, fa) = clock(energy_cct)
        r["cct_energy"], r["V_cr (pebs)"] = fa.cct_energy, fa.V_cr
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


def _num(v, fmt="{:.3f}"):
    return "n/a" if v is None or v != v else fmt.format(v)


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
    print("| case (devices) | " + " | ".join(f"{c} (s)" for c in cols)
          + " | V_cr uep / pebs | energy CCT, confirmed, simulated (s) | speed-up of the"
          " confirmed energy CCT (energy CCT + confirmation) vs sim CCT | peak MB |")
    print("|---|" + "---|" * (len(cols) + 4))
    for r in rows:
        # the default verdict's CCT is the confirmed one: its time includes the confirmation;
        # a row whose CCT was not confirmed is decided by simulation and gets no speed-up
        if r["cct_confirmed"] is None:
            speed = "uncertified: decided by simulation"
        else:
            speed = f"{r['CCT by simulation'] / (r['energy CCT (all)'] + r['confirm CCT']):.2f}x"
        vc = f"{_num(r['V_cr (uep)'], '{:.3g}')} / {_num(r['V_cr (pebs)'], '{:.3g}')}"
        ccts = (f"{_num(r['cct_energy'])}, {_num(r['cct_confirmed'])}, "
                f"{_num(r['cct_simulation'])}")
        print(f"| {r['case']} | " + " | ".join(_num(r[c]) for c in cols)
              + f" | {vc} | {ccts} | {speed} | {r['peak MB']:.0f} |")
    print("\nn/a: V_cr uncertified (None), no CCT found, or a step skipped above 200 devices.")


if __name__ == "__main__":
    main()
