"""Screening benchmark: contingencies per second for 1 and 2 workers, energy screening
against simulation screening of the same list (what a user would otherwise run: the
simulated CCT by search, or one 30 s simulation per contingency at t_c).

    python benchmarks/bench_screen.py [--case ieee14_mixed] [--contingencies line-trips]

Every row is timed from a cold start of the call (cluster start-up, model builds and V_cr
included); the energy screen of the same list is also timed warm (second call in-process,
V_cr memoised per post-fault network).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import energyfn
from energyfn.verdict.cct import cct_simulation
from energyfn.workflows.screen import _MODELS, contingency_list, screen
from energyfn.simulation.scenario import scenario
from energyfn.simulation.simulate import Simulator


def sim_screen(case, conts, t_clear):
    model = energyfn.build_model(case)
    sim = Simulator(model)
    out = {}
    for c in conts:
        sc = scenario(model, c.fault)
        if t_clear is None:
            out[c.name] = cct_simulation(sim, sc)[0]
        else:
            o = sim.run(sc, t_clear, 30.0, with_energy=False).outcome.value
            out[c.name] = "stable" if o == "returned_to_sep" else (
                "unstable" if o == "pole_slip" else "undecided")
    return out


def agreement(res, ref, t_clear):
    """(same, differ, undecided by the energy screen) over the contingencies both ran.

    t_c mode: the energy screen's verdict against the simulated outcome. CCT mode: the
    confirmed energy CCT must not exceed the simulated CCT (a lower bound, not equal)."""
    same = differ = undecided = 0
    for r in res.ranking.rows:
        name = r["contingency"]
        if name not in ref:
            continue
        if t_clear is not None:
            v = r.get("predicted")
            if v not in ("stable", "unstable"):
                undecided += 1
            elif v == ref[name]:
                same += 1
            else:
                differ += 1
        else:
            c = r.get("cct_confirmed")
            if c is None:
                undecided += 1
            elif ref[name] is None or c <= ref[name] + 1e-3:
                same += 1
            else:
                differ += 1
    return same, differ, undecided


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="ieee14_mixed")
    ap.add_argument("--contingencies", default="line-trips")
    a = ap.parse_args(argv)
    case = energyfn.load_case(a.case)
    if case.default_variant:
        case = case.variant(case.default_variant)
    conts, _ = contingency_list(case, a.contingencies)
    rows, last, agree = [], {}, {}
    tmp = Path(tempfile.mkdtemp())
    for mode, tc in (("t_c = 0.07 s", 0.07), ("CCT", None)):
        for w in (1, 2):
            d = tmp / f"{mode[:3]}{w}"
            _MODELS.clear()           # 1 worker runs in this process: make it cold too
            t0 = time.perf_counter()
            res = screen(case, conts, d, t_clear=tc, workers=w)
            t = time.perf_counter() - t0
            rows.append((f"energy screen, {mode}, {w} worker(s), cold", t, len(conts)))
            last[mode] = res
        shutil.rmtree(tmp / "warm", ignore_errors=True)
        shutil.rmtree(tmp / "warm0", ignore_errors=True)
        screen(case, conts, tmp / "warm0", t_clear=tc)      # warm this process up
        t0 = time.perf_counter()
        screen(case, conts, tmp / "warm", t_clear=tc)       # models/V_cr of this process
        rows.append((f"energy screen, {mode}, 1 worker, warm", time.perf_counter() - t0,
                     len(conts)))
        shutil.rmtree(tmp / "warm", ignore_errors=True)
        t0 = time.perf_counter()
        ref = sim_screen(case, conts, tc)
        rows.append((f"simulation screen, {mode}, 1 process", time.perf_counter() - t0,
                     len(conts)))
        agree[mode] = agreement(last[mode], ref, tc)
    shutil.rmtree(tmp, ignore_errors=True)
    print(f"# {a.case}, {a.contingencies}: {len(conts)} contingencies\n")
    print("| task | time (s) | contingencies/s |")
    print("|---|---|---|")
    for lab, t, n in rows:
        print(f"| {lab} | {t:.2f} | {n / t:.2f} |")
    print("\n| mode | same verdict as simulation | different | undecided by the energy screen "
          "(decided by simulation) |")
    print("|---|---|---|---|")
    for mode, (a_, b_, c_) in agree.items():
        print(f"| {mode} | {a_} | {b_} | {c_} |")
    print("\nt_c mode: an energy 'unstable' is a first exit before t_c, not a proof of "
          "instability; CCT mode: 'same' means the confirmed energy CCT <= simulated CCT.")


if __name__ == "__main__":
    main()
