"""The proved ellipsoid's cost per post-fault network against one warm 1 s simulation of that
network (docs/method.md C11; issue: the certificate costs at most one warm 1 s simulation and
stays under 5 s at 393 devices; results in docs/measurements.md, C11).

    python benchmarks/bench_certificate.py [--grids ieee14_mixed,...] [--lines 3] [--big]

``--big`` adds ``activsg2000_mixed`` (393 devices, 786 states: about 2 minutes). For the
first ``--lines`` line trips of each grid (faulted at the from bus, cleared at 0.1 s): the
certificate built from scratch (``analysis.certificate._build_certificate``, no cache), median of 3
(1 above 100 devices), its status, Q ratio, level c and proved rate mu, and a warm 1 s
post-fault run of the same network from the state at clearing, the confirmation's first
second (the verdict's own ``segment_simulator``: the full-network DAE at scale), median of
3 (1). One thread.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_linsolve import _header, _models  # noqa: E402


def _median_time(fn, k: int) -> tuple[float, object]:
    out, ts = None, []
    for _ in range(k):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def main(argv=None):
    from energyfn.analysis.certificate import Q_RATIOS, _build_certificate
    from energyfn.workflows.screen import contingency_list
    from energyfn.simulation.scenario import scenario
    from energyfn.simulation.simulate import Simulator, segment_simulator

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", default="ieee14_mixed,ieee9_mixed,ieee39_inverters,"
                                       "ieee39_mixed,ieee118_mixed,synthetic200")
    ap.add_argument("--lines", type=int, default=3)
    ap.add_argument("--big", action="store_true")
    a = ap.parse_args(argv)
    grids = a.grids.split(",") + (["activsg2000_mixed"] if a.big else [])
    _header("grid", "states", "contingency", "certificate (s)", "status", "Q ratio", "c", "mu",
            "warm 1 s simulation (s)", "certificate / simulation")
    for g, case, model in _models(grids):
        sim = segment_simulator(Simulator(model))
        k = 1 if model.N > 100 else 3
        conts = [c for c in contingency_list(case, "line-trips")[0]
                 if c.fault.bus == c.fault.trip[0]][:a.lines]
        for cont in conts:
            sc = scenario(model, cont.fault)
            t_c, cert = _median_time(
                lambda: _build_certificate(model, sc.sep_post, Q_RATIOS), k)
            # the confirmation's first second: from the state at clearing (t_c = 0.1 s)
            x0 = sim.segment(sc, "fault", sc.sep_pre.x, 0.1, 1)[1][-1]
            sim.segment(sc, "post", x0, 1.0, 10)              # warm: integrator built
            t_s, _ = _median_time(lambda: sim.segment(sc, "post", x0, 1.0, 10), k)
            info = cert.info or {}
            print(f"| {g} | {model.nx} | {cont.name} | {t_c:.3f} | {cert.status} | "
                  f"{info.get('q_ratio', float('nan')):g} | {cert.c:.3g} | "
                  f"{info.get('mu', float('nan')):.2g} | {t_s:.3f} | {t_c / t_s:.1f} |",
                  flush=True)


if __name__ == "__main__":
    main()
