"""The energy analysis at scale, step by step, against one 30 s simulation (issue: the energy
method pays for itself at 2,000 buses, item 1).

Per contingency of a seeded sample of line trips (each line faulted at one end and cleared by
tripping it), warm (model and integrators built on a first contingency, not timed), one
thread:

* ``energy CCT``: ``critical_clearing_time(model, fault, "energy", confirm=False)``, the
  whole call a user waits for (post-fault SEP, energy function, analysis);
* ``simulate 30 s``: ``simulate(model, fault, t_clear=0.1, t_end=30)``, the baseline a user
  would otherwise pick, in the same process right after;
* the steps inside the energy CCT, from a profile of the same call (cumulative seconds of
  the functions named in the table; they are the same in every revision measured).

``--against SRC`` runs the same sample with the package at SRC (another checkout's ``src``,
e.g. a worktree of the revision before a change) in a second process right after, and prints
both tables and the medians side by side: before and after on one machine, in one run.

    python benchmarks/bench_analysis_scale.py [--grid activsg2000_mixed] [--n 6]
                                              [--against /path/to/old/src] [--json F]

``--basin FAULT`` instead follows the basin test's reduced angle flow from stored fault-on
states of FAULT (a sample every ~0.17 s up to 2 s) over spans of 1, 4, 16 and 64 and prints
its distance to the SEP after each (C14: within 0.1 rad is "returns").
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# (column, file suffix, function name): cumulative seconds in the profile
STEPS = (("fault-on run", "simulation/simulate.py", "segment"),
         ("basin tests", "verdict/exitpoint.py", "_returns"),
         ("V, M along", "simulation/annotate.py", "energy_along"),
         ("CUEP flows", "verdict/exitpoint.py", "_flow"),
         ("CUEP Newton", "analysis/equilibria.py", "solve_equilibrium"),
         ("closest UEP", "analysis/critical.py", "critical_energy"))


def worker(grid: str, n: int, seed: int) -> list[dict]:
    import cProfile
    import pstats
    import warnings

    import numpy as np

    import energyfn
    from energyfn.threads import limit
    from energyfn.workflows.screen import contingency_list

    warnings.simplefilter("ignore")
    rows = []
    with limit(1):
        c = energyfn.load_case(grid)
        case = c.variant(c.default_variant) if c.default_variant else c
        model = energyfn.build_model(case)
        sim = energyfn.Simulator(model)
        conts, _ = contingency_list(case, "line-trips")
        rng = np.random.default_rng(seed)
        pick = [conts[i] for i in rng.choice(len(conts), n + 1, replace=False)]
        for j, cont in enumerate(pick):
            pr = cProfile.Profile()
            t0 = time.perf_counter()
            pr.enable()
            r = energyfn.critical_clearing_time(model, cont.fault, "energy", confirm=False,
                                                sim=sim)
            pr.disable()
            t1 = time.perf_counter()
            energyfn.simulate(model, cont.fault, t_clear=0.1, t_end=30.0)
            t2 = time.perf_counter()
            if j == 0:
                continue            # the warm-up: builds the integrators and maps
            st = pstats.Stats(pr).stats
            row = {"name": cont.name, "energy": t1 - t0, "sim30": t2 - t1,
                   "cct": r.cct_energy, "source": r.V_cr_source}
            for col, suffix, fn in STEPS:
                row[col] = sum(v[3] for k, v in st.items()
                               if k[0].endswith(suffix) and k[2] == fn)
            rows.append(row)
            print(f"  {cont.name}: {t1 - t0:.2f} s against {t2 - t1:.2f} s", file=sys.stderr,
                  flush=True)
    return rows


def basin_probe(grid: str, fault: str, t_max: float = 2.0) -> None:
    """The reduced flow's distance to the SEP after spans 1, 4, 16, 64 from fault-on states."""
    import warnings

    import numpy as np

    import energyfn
    from energyfn.analysis.energy import energy_function
    from energyfn.simulation.scenario import scenario
    from energyfn.threads import limit
    from energyfn.verdict.exitpoint import _angle_flow
    from energyfn.verdict.faulton import fault_on

    warnings.simplefilter("ignore")
    with limit(1):
        c = energyfn.load_case(grid)
        model = energyfn.build_model(c.variant(c.default_variant) if c.default_variant else c)
        sc = scenario(model, fault)
        fo = fault_on(energyfn.Simulator(model), sc, energy_function(model, sc.sep_post),
                      t_max)
        F1, sep = _angle_flow(model)[2], sc.sep_post
        spans = (1.0, 4.0, 16.0, 64.0)
        print(f"| t (s) | " + " | ".join(f"span {s:g}" for s in spans) + " |")
        print("|---|" + "---|" * len(spans))
        K = fo.t.size
        for k in list(range(0, K, max(K // 12, 1))) + [K - 1]:
            out = []
            for span in spans:
                pv = model.layout.pack(span, sep.p, sep.iref, sep.net)
                end = np.asarray(F1(x0=fo.x[k, :model.N], p=pv)["xf"])[:, -1]
                out.append(f"{np.max(np.abs(end - sep.delta)):.3g}")
            print(f"| {fo.t[k]:.3f} | " + " | ".join(out) + " |")


def table(label: str, rows: list[dict]) -> None:
    import numpy as np

    cols = ["energy", "sim30"] + [c for c, _, _ in STEPS]
    print(f"\n{label}")
    print(f"| contingency | CCT (s) | source | " + " | ".join(cols) + " | energy / sim |")
    print("|---|---|---|" + "---|" * (len(cols) + 1))
    for r in rows:
        cct = "-" if r["cct"] is None else f"{r['cct']:.3f}"
        print(f"| {r['name']} | {cct} | {r['source']} | "
              + " | ".join(f"{r[c]:.2f}" for c in cols)
              + f" | {r['energy'] / r['sim30']:.2f} |")
    med = {c: float(np.median([r[c] for r in rows])) for c in cols}
    ratio = float(np.median([r["energy"] / r["sim30"] for r in rows]))
    print("| **median** | | | " + " | ".join(f"{med[c]:.2f}" for c in cols)
          + f" | **{ratio:.2f}** |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default="activsg2000_mixed")
    ap.add_argument("--n", type=int, default=6, help="line trips timed (after one warm-up)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--against", default=None,
                    help="another checkout's src directory: the same sample with it, after")
    ap.add_argument("--json", default=None, help="write the rows here")
    ap.add_argument("--basin", default=None, metavar="FAULT",
                    help="follow the basin test's flow from FAULT's fault-on states")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.basin:
        basin_probe(a.grid, a.basin)
        return 0
    if a.worker:
        json.dump(worker(a.grid, a.n, a.seed), sys.stdout)
        return 0
    runs = {}
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, "src")
    for label, src in (("this checkout", here), ("--against " + str(a.against), a.against)):
        if src is None:
            continue
        env = dict(os.environ, PYTHONPATH=os.path.abspath(src))
        print(f"{label}:", file=sys.stderr, flush=True)
        out = subprocess.run([sys.executable, __file__, "--worker", "--grid", a.grid,
                              "--n", str(a.n), "--seed", str(a.seed)], env=env,
                             stdout=subprocess.PIPE, check=True).stdout
        runs[label] = json.loads(out)
    for label, rows in runs.items():
        table(f"{a.grid}, {label} (seconds; warm, one thread)", rows)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(runs, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
