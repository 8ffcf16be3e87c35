"""CCTs with and without current limiters (GFM: docs/method.md C20; GFL ride-through: C21;
results in docs/measurements.md, C20-C22).

Each GFM inverter is rated at its operating current over 0.9 (as a machine's S_n is raised
to |S_g| / 0.9), so ``i_max = k`` here means k times that rated current, on the system base
i_max = k |i_SEP| / 0.9. Per case, fault and k: the CCT by simulation (bisection to 1 ms,
the reference) and the default verdict's confirmed CCT (pebs + certified post-fault
simulation, the largest t_c it proves), the peak GFM current at the simulated CCT, and the
wall time of both. Usage::

    python benchmarks/bench_limiters.py [--cases ieee14_mixed:case1,ieee39_mixed] [--json F]
        [--faults bus16_fault] [--levels none,1.5,1.1] [--limit gfm|gfl|both] [--priority q|d]

``--limit gfl`` limits the GFL inverters instead (rated the same way), so they ride through
(k_q 2, v_th 0.9, the priority given); ``both`` limits every inverter. ``--limiting
virtual_impedance`` limits the GFMs by a virtual impedance (C22) instead of saturation.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np

import energyfn
from energyfn.verdict.cct import critical_clearing_time
from energyfn.analysis.equilibria import find_sep
from energyfn.model.limits import peak_currents
from energyfn.simulation.scenario import scenario
from energyfn.simulation.simulate import Simulator

FAULTS = {"ieee14_mixed": ("bus4_fault", "ug_sag", "fault4_trip4-5"),
          "ieee39_mixed": ("bus16_fault", "ug_sag", "bus26_trip_26_29")}
LEVELS = (None, 1.5, 1.4, 1.3, 1.2, 1.1)


def rated_currents(case) -> tuple[np.ndarray, np.ndarray]:
    """|i| of every GFM and every GFL at the unlimited pre-fault SEP, over 0.9."""
    m = energyfn.build_model(case)
    sep = find_sep(m)
    out = m.outputs(sep.x, sep.p, sep.iref, sep.net)
    return (np.hypot(np.asarray(out[4]).ravel(), np.asarray(out[5]).ravel()) / 0.9,
            np.hypot(sep.iref[:m.n], sep.iref[m.n:]) / 0.9)


def limited_case(case, k: float | None, rated, limit: str, priority: str,
                 limiting: str = "saturation"):
    if k is None:
        return case
    over = {}
    if limit in ("gfm", "both"):
        over.update({f"gfm{i + 1}.i_max": float(k * rated[0][i])
                     for i, g in enumerate(case.gfm) if g.kind == "inverter"})
    if limit in ("gfl", "both"):
        over.update({f"gfl{i + 1}.i_max": float(k * rated[1][i]) for i in range(len(case.gfl))})
    c = case.with_params(over)
    if limit in ("gfl", "both") and priority != "q":
        c = replace(c, gfl=tuple(replace(g, priority=priority) for g in c.gfl))
    if limit in ("gfm", "both") and limiting != "saturation":
        c = replace(c, gfm=tuple(replace(g, limiting=limiting) if g.limited else g
                                 for g in c.gfm))
    return c


def row(case, fault: str, k: float | None, rated, limit: str = "gfm",
        priority: str = "q", limiting: str = "saturation") -> dict:
    inv = [i for i, g in enumerate(case.gfm) if g.kind == "inverter"]
    c = limited_case(case, k, rated, limit, priority, limiting)
    t0 = time.perf_counter()
    model = energyfn.build_model(c)
    sim = Simulator(model)
    r = critical_clearing_time(model, fault, "both", sim=sim)
    wall = time.perf_counter() - t0
    peak = None
    if r.cct_simulation is not None:
        sc = scenario(model, fault)
        tr = sim.run(sc, r.cct_simulation, 10.0, with_energy=False)
        pk = peak_currents(model, sc, tr)
        peak = {case.gfm[i].name: round(float(pk[case.gfm[i].name] / rated[0][i]), 3)
                for i in inv}
        peak.update({g.name: round(float(pk[g.name] / rated[1][i]), 3)
                     for i, g in enumerate(case.gfl) if limit != "gfm"})
    return {"fault": fault, "i_max_rated": k, "cct_simulation": r.cct_simulation,
            "cct_confirmed": r.cct_confirmed, "cct_energy": r.cct_energy,
            "peak_over_rated_at_cct": peak, "wall_s": round(wall, 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="ieee14_mixed:case1,ieee39_mixed")
    ap.add_argument("--json", default=None)
    ap.add_argument("--faults", default=None, help="comma list (default: FAULTS of the case)")
    ap.add_argument("--levels", default=None,
                    help="comma list of k, 'none' for no limit (default: none,1.5,...,1.1)")
    ap.add_argument("--limit", default="gfm", choices=("gfm", "gfl", "both"))
    ap.add_argument("--priority", default="q", choices=("q", "d"))
    ap.add_argument("--limiting", default="saturation",
                    choices=("saturation", "virtual_impedance"))
    a = ap.parse_args()
    levels = LEVELS if a.levels is None else tuple(
        None if v == "none" else float(v) for v in a.levels.split(","))
    out = {}
    for spec in a.cases.split(","):
        name, _, variant = spec.partition(":")
        case = energyfn.load_case(name)
        case = case.variant(variant) if variant else case
        rated = rated_currents(case)
        rows = []
        print(f"\n{spec}: limits on {a.limit} (GFL priority {a.priority}, GFM "
              f"{a.limiting}); rated current "
              f"(system p.u.) "
              + ", ".join([f"{case.gfm[i].name} {rated[0][i]:.3f}"
                           for i in range(len(case.gfm)) if case.gfm[i].kind == "inverter"]
                          + [f"{g.name} {rated[1][i]:.3f}" for i, g in enumerate(case.gfl)]))
        print(f"{'fault':18} {'i_max':>6} {'CCT sim':>9} {'CCT conf':>9} {'peak/rated':>22} "
              f"{'wall s':>7}")
        for fault in (a.faults.split(",") if a.faults else FAULTS[name]):
            for k in levels:
                r = row(case, fault, k, rated, a.limit, a.priority, a.limiting)
                rows.append(r)
                fmt = lambda v: "-" if v is None else f"{v:.4f}"   # noqa: E731
                print(f"{fault:18} {'none' if k is None else k:>6} {fmt(r['cct_simulation']):>9}"
                      f" {fmt(r['cct_confirmed']):>9} {str(r['peak_over_rated_at_cct']):>22} "
                      f"{r['wall_s']:>7}", flush=True)
        out[spec] = {"rated_gfm": rated[0].tolist(), "rated_gfl": rated[1].tolist(),
                     "limit": a.limit, "priority": a.priority, "limiting": a.limiting,
                     "rows": rows}
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
