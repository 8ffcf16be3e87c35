"""Certified share and tightness of each energy function (docs/method.md C18; results in
docs/measurements.md, C18).

    python benchmarks/bench_certified.py [--per 12] [--workers 2] [--grids a,b] [--no-confirm]
                                         [--json rows.json] [--table rows.json]

Per grid, a fixed-seed sample of ``--per`` bus faults and ``--per`` line trips (fault at one
end, cleared by tripping the line); faults the product declares not assessable (a fault at
an ideal GFM bus or a machine's internal bus) are left out of the sample and counted apart.
For each contingency: the simulated CCT (cct_simulation's search, 30 s runs followed while
decaying, 1 ms; the formulation of a plain simulation, the sparse network DAE at scale),
and for each energy function with the default criterion: certified (V_cr > 0 with the SEP
inside Omega, C9), the energy CCT (first exit) and, unless ``--no-confirm``, the confirmed
CCT (the largest t_c below it whose post-fault run enters the proved ellipsoid, C11).

Both CCTs are searched up to t_max = 2 s, so both are capped there: "no exit up to t_max"
(energy) and "stable when cleared at t_max" (simulation) count as a CCT of t_max, the
largest the search answers. Columns: certified / assessable; median and 10th percentile of
capped energy CCT / capped simulated CCT over the certified contingencies (1 where both say
"at least t_max"); both capped = how many of those; median (both finite) = the median over
the contingencies with both CCTs below t_max alone, and their number; optimistic = capped energy CCT > capped
simulated CCT + 1 ms (each such contingency has false-stable t_c for the energy verdict
alone; "no exit up to t_max" against a finite simulated CCT counts); confirmed optimistic =
confirmed CCT > capped simulated CCT + 1 ms (must be 0); s/contingency = the energy analysis
time per contingency (warm model).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

GRIDS = ("ieee9_mixed", "ieee14_mixed", "ieee39_inverters", "ieee39_mixed", "ieee118_mixed",
         "case39_machines", "case39_coi", "synthetic50", "synthetic200")
KINDS = ("paper", "tef")


def load_grid(name: str, tmp: Path):
    """A bundled case, the machines-only IEEE 39 (every generator but the infinite bus 31 a
    classical machine; or every generator, with no infinite bus) or a synthetic inverter
    grid (benchmarks/synthetic.py)."""
    import energyfn
    from energyfn.network.machines import case_toml

    if name in ("case39_machines", "case39_coi"):
        # case39_coi: every generator, bus 31's too, a machine: no infinite bus (C19, C23)
        p = tmp / f"{name}.toml"
        root = Path(__file__).resolve().parents[1]
        kw = dict(slack_kind="machine") if name == "case39_coi" else dict(gfm=[], gfl=[])
        p.write_text(case_toml(str(root / "models" / "case39.m"), **kw))
        return energyfn.load_case(p)
    if name.startswith("synthetic"):
        from synthetic import write_synthetic

        return energyfn.load_case(write_synthetic(tmp / name, int(name[9:])))
    c = energyfn.load_case(name)
    return c.variant(c.default_variant) if c.default_variant else c


def sample(case, per: int, seed: int):
    from energyfn.workflows.screen import contingency_list

    rng = np.random.default_rng(seed)
    out, notes = [], []
    for spec in ("bus-faults", "line-trips"):
        conts, nt = contingency_list(case, spec)
        notes += [n for n in nt if "not assessable" in n]
        k = min(per, len(conts))
        out += [conts[i] for i in sorted(rng.choice(len(conts), k, replace=False))]
    return out, notes


@contextmanager
def open_grid(name: str, per: int, seed: int):
    """One thread, the grid's model, its simulator, the reference simulator (the network
    DAE at scale) and the seeded sample: (model, sim, ref, contingencies, notes)."""
    import energyfn
    from energyfn.simulation.simulate import Simulator
    from energyfn.threads import limit

    with limit(1), tempfile.TemporaryDirectory() as d:
        case = load_grid(name, Path(d))
        model = energyfn.build_model(case)
        conts, notes = sample(case, per, seed)
        yield model, Simulator(model), Simulator(model, "auto"), conts, notes


def run_grid(args) -> dict:
    name, per, seed, confirm = args

    from energyfn.verdict.cct import cct_confirmed, cct_simulation
    from energyfn.analysis.energy import energy_function
    from energyfn.errors import EnergyfnError
    from energyfn.simulation.scenario import scenario
    from energyfn.conventions import DEFAULT_CRITERION
    from energyfn.verdict.analysis import analyse_fault

    with open_grid(name, per, seed) as (model, sim, ref, conts, notes):
        rows = []
        for c in conts:
            try:
                sc = scenario(model, c.fault)
                c_sim = cct_simulation(ref, sc)[0]
            except EnergyfnError as exc:
                rows.append({"name": c.name, "error": str(exc)})
                continue
            row = {"name": c.name, "cct_sim": c_sim}
            for kind in KINDS:
                if kind == "paper" and model.coi:
                    continue            # the paper's V needs an infinite bus (C23)
                t0 = time.perf_counter()
                try:
                    E = energy_function(model, sc.sep_post, kind=kind)
                    fa = analyse_fault(sim, sc, E, DEFAULT_CRITERION)
                    conf = cct_confirmed(sim, fa) if (confirm and fa.certified) else None
                    row[kind] = {"certified": fa.certified, "cct": fa.cct_energy,
                                 "t_end": fa.exit.t_end if fa.exit is not None else None,
                                 "confirmed": conf, "why": fa.reason or ""}
                except EnergyfnError as exc:
                    row[kind] = {"certified": False, "cct": None, "confirmed": None,
                                 "why": f"{type(exc).__name__}: {exc}"}
                row[kind]["seconds"] = time.perf_counter() - t0
            rows.append(row)
    return {"grid": name, "rows": rows, "not_assessable": len(notes), "criterion":
            DEFAULT_CRITERION}


T_MAX = 2.0    # the CCT searches' t_max (cct_simulation's and analyse_fault's defaults)


def capped(r: dict, kind: str) -> tuple[float, float]:
    """(energy CCT, simulated CCT), each capped at T_MAX: no exit up to t_end >= T_MAX, or a
    stable run at T_MAX, counts as T_MAX (no exit before an earlier t_end counts as t_end)."""
    e = r[kind]["cct"] if r[kind]["cct"] is not None else r[kind]["t_end"]
    s = r["cct_sim"] if r["cct_sim"] is not None else T_MAX
    return min(e, T_MAX), min(s, T_MAX)


def summarise(res: dict, kind: str) -> dict:
    rows = [r for r in res["rows"] if kind in r]
    cert = [r for r in rows if r[kind]["certified"]]
    pairs = [capped(r, kind) for r in cert]
    ratios = [e / s for e, s in pairs if s > 0]
    finite = [r[kind]["cct"] / r["cct_sim"] for r in cert
              if r[kind]["cct"] is not None and r["cct_sim"]]
    opt = sum(1 for e, s in pairs if e > s + 1e-3)
    copt = sum(1 for r, (e, s) in zip(cert, pairs) if r[kind]["confirmed"] is not None
               and r[kind]["confirmed"] > s + 1e-3)
    secs = [r[kind]["seconds"] for r in rows]
    return {"n": len(rows), "certified": len(cert),
            "median": float(np.median(ratios)) if ratios else None,
            "median_finite": float(np.median(finite)) if finite else None,
            "n_finite": len(finite),
            "p10": float(np.percentile(ratios, 10)) if ratios else None,
            "both_capped": sum(1 for e, s in pairs if e >= T_MAX and s >= T_MAX),
            "optimistic": opt, "confirmed_optimistic": copt,
            "seconds": float(np.mean(secs)) if secs else None,
            "errors": sum(1 for r in res["rows"] if "error" in r)}


def _f(v, fmt="{:.2f}"):
    return "n/a" if v is None else fmt.format(v)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per", type=int, default=12, help="bus faults and line trips per grid")
    ap.add_argument("--seed", type=int, default=20261215)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--grids", default=",".join(GRIDS))
    ap.add_argument("--no-confirm", action="store_true")
    ap.add_argument("--json", help="write every row (per grid, per contingency) to this file")
    ap.add_argument("--table", help="print the table of a --json file again (no run)")
    a = ap.parse_args(argv)
    grids = [g for g in a.grids.split(",") if g]
    tasks = [(g, a.per, a.seed, not a.no_confirm) for g in grids]
    t0 = time.perf_counter()
    print(f"# certified share per grid and energy function (criterion pebs, seed {a.seed}, "
          f"{a.per} bus faults + {a.per} line trips per grid)\n")
    print("| grid | energy | certified | not assessable | CCT ratio median | p10 | both capped | "
          "median (both finite) | optimistic (energy alone) | confirmed optimistic | "
          "s/contingency |")
    print("|---|---|---|---|---|---|---|---|---|---|---|", flush=True)

    def show(res):
        for kind in KINDS:
            s = summarise(res, kind)
            if not s["n"]:
                print(f"| {res['grid']} | {kind} | n/a (needs an infinite bus) | | | | | | | | |")
                continue
            print(f"| {res['grid']} | {kind} | {s['certified']}/{s['n']} | "
                  f"{res['not_assessable']} | {_f(s['median'])} | {_f(s['p10'])} | "
                  f"{s['both_capped']} | {_f(s['median_finite'])} ({s['n_finite']}) | "
                  f"{s['optimistic']} | {s['confirmed_optimistic']} | {_f(s['seconds'])} |",
                  flush=True)

    results = []
    if a.table:
        import json

        for res in json.loads(Path(a.table).read_text()):
            show(res)
        return
    if a.workers > 1:
        from concurrent.futures import as_completed

        with ProcessPoolExecutor(a.workers) as ex:
            for fut in as_completed([ex.submit(run_grid, t) for t in tasks]):
                results.append(fut.result())
                show(results[-1])
    else:
        for t in tasks:
            results.append(run_grid(t))
            show(results[-1])
    print(f"\n({time.perf_counter() - t0:.0f} s wall)")
    if a.json:
        import json

        Path(a.json).write_text(json.dumps(results, indent=1))
    print("\nuncertified, why (first message):")
    for res in results:
        for r in res["rows"]:
            for kind in KINDS:
                if kind in r and not r[kind]["certified"]:
                    print(f"- {res['grid']} {r['name']} [{kind}]: {r[kind]['why'][:160]}")
            if "error" in r:
                print(f"- {res['grid']} {r['name']}: error {r['error'][:160]}")


if __name__ == "__main__":
    main()
