"""energyfn against ANDES (an optional peer, never a runtime dependency) on the same grid:
MATPOWER case39, every generator a classical machine (ANDES GENCLS), H = 4 s, D = 1,
faults through x_f = 1e-4 p.u. in both tools,
x'_d = 0.25 on the rating energyfn uses (S_n = max(mBase, |S_g|/0.9)), constant-impedance
loads at the power-flow voltages.

Two settings: the slack (bus 31) an infinite bus in both tools (ANDES: a slack with no
dynamic model), and no infinite bus (energyfn ``--slack machine``; ANDES: GENCLS at bus 31
too). Per fault: the largest difference of the machines' angles from their centre of
inertia over a 5 s run cleared at 0.1 s, the CCT by bisection (to 1 ms, 10 s runs, a run is
unstable once an angle is 2 pi from the SEP, measured from the centre of inertia;
an ANDES run that stops after an angle has turned by pi/2 counts as unstable)
in both tools, and the wall times (energyfn warm; ANDES per run).

    python benchmarks/bench_andes.py [--faults 16,4,25,16/16-17] [--no-cct]
    python benchmarks/bench_andes.py --genrou [--grids kundur:8,ieee14:4,npcc:21]

``--genrou``: ANDES's own PSS/E grids (.raw + .dyr) with GENROU machines, no infinite bus,
against energyfn's classical reduction of the same files (``case new --slack machine``)
with the damper damping of docs/method.md C24 and, beside it, undamped (``--damping
data``). ANDES runs twice: GENROU at constant field voltage and mechanical power (the
exciter, governor and stabiliser records removed from the .dyr it reads: field forcing is
not damping), and GENROU with its exciters and governors (stabilisers removed). ANDES's
event records (Toggle) are removed in both. Loads constant impedance in both tools, the
fault through x_f = 1e-4 p.u. from t = 1 s, a slip (an angle 2 pi from its pre-fault value,
from the centre of inertia) within 5 s after clearing is unstable, the CCT bisected on
[0, 1] s to 2 ms. Nothing is fitted. Results: docs/measurements.md, C19 and C24.

A fault ``B/F-T`` is a fault at bus B cleared by tripping branch F-T (ANDES: a Toggle of that
Line at the clearing time, with the Fault's own clearing).

A row where ANDES's integrator fails ("time step reduced to zero" and the like) says so
instead of printing a difference; the third, independent simulation of
tests/test_slack_machine.py (pypower + scipy) is the referee there.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SLIP = 2 * np.pi
XF = 1e-4         # the fault reactance in both tools (ANDES's default; its Newton fails on
#                   some buses at 1e-6); energyfn's fault is "busN:z=0.0001j"


def energyfn_case(slack_kind: str):
    import energyfn
    from energyfn.network.machines import case_toml

    d = Path(tempfile.mkdtemp())
    p = d / f"case39_{slack_kind}.toml"
    p.write_text(case_toml(str(ROOT / "models" / "case39.m"), slack_kind=slack_kind))
    return energyfn.load_case(p)


def andes_system(case, fault_bus: int, t_c: float, slack_machine: bool, trip=None):
    """ANDES's case39 with a GENCLS per energyfn machine (same H, D, x'_d, S_n) and a fault
    at ``fault_bus`` from t = 1 s (after a settled second) cleared at 1 + t_c, by tripping
    the line ``trip`` (from, to) too when given."""
    import andes

    andes.config_logger(stream_level=50)
    ss = andes.load(str(ROOT / "models" / "case39.m"), setup=False, no_output=True,
                    default_config=True)
    gens = {int(b): i for mdl in (ss.PV, ss.Slack) for i, b in zip(mdl.idx.v, mdl.bus.v)}
    vn = dict(zip(ss.Bus.idx.v, ss.Bus.Vn.v))   # GENCLS's Vn must be its bus's (else ANDES
    #                                             rescales x'_d by (Vn / V_bus)^2)
    for g in case.gfm:
        if g.kind != "machine":
            continue
        ss.add("GENCLS", {"bus": g.terminal, "gen": gens[g.terminal], "Sn": g.mbase,
                          "Vn": vn[g.terminal],
                          "M": g.J * case.base.S_base / g.mbase, "D": g.D * case.base.S_base / g.mbase,
                          "xd1": g.xd_p, "ra": 0.0})
    if not slack_machine:
        assert case.slack.bus not in {g.terminal for g in case.gfm}
    ss.add("Fault", {"bus": fault_bus, "tf": 1.0, "tc": 1.0 + t_c, "xf": XF, "rf": 0.0})
    if trip is not None:
        ends = {int(trip[0]), int(trip[1])}
        line = [i for i, a, b in zip(ss.Line.idx.v, ss.Line.bus1.v, ss.Line.bus2.v)
                if {int(a), int(b)} == ends]
        assert len(line) == 1, line
        ss.add("Toggle", {"model": "Line", "dev": line[0], "t": 1.0 + t_c})
    ss.setup()
    # (ANDES restores the pre-fault algebraic values at clearing. Without an infinite bus the
    # angles have moved by then and its Newton stops there, "time step reduced to zero",
    # from t_c ~ 0.25 s on bus 16; the other choices, restore = 0 or mode 3, converge to a
    # wrong branch, unstable at every t_c (measured). So the default is kept, failures shown.)
    ss.PQ.config.p2p, ss.PQ.config.p2z = 0.0, 1.0        # constant-impedance loads
    ss.PQ.config.q2q, ss.PQ.config.q2z = 0.0, 1.0
    ss.PFlow.config.tol = 1e-10
    ss.PFlow.run()
    return ss


def andes_run(case, fault_bus, t_c, t_end, slack_machine, trip=None):
    """(t - 1 s, angles relative to their centre of inertia, status, wall s) of one ANDES run."""
    ss = andes_system(case, fault_bus, t_c, slack_machine, trip)
    ss.TDS.config.tf = 1.0 + t_end
    ss.TDS.config.tstep = 1 / 240
    ss.TDS.config.no_tqdm = 1
    ss.TDS.config.criteria = 0        # (its own stop at 180 deg of separation: the slip rule
    #                                   below is energyfn's, the same for both tools)
    t0 = time.perf_counter()
    ok = ss.TDS.run()
    wall = time.perf_counter() - t0
    ts = np.asarray(ss.dae.ts.t)
    d = np.asarray(ss.dae.ts.x[:, ss.GENCLS.delta.a])
    M = ss.GENCLS.M.v                      # (2H S_n / S_b: already on the system base)
    coi = d @ M / M.sum()
    ok = bool(ok) and ts[-1] >= 1.0 + t_end - 1e-6
    return ts - 1.0, d - coi[:, None], ok, wall


def energyfn_run(model, sim, sc, t_c, t_end):
    tr = sim.run(sc, t_c, t_end, with_energy=False)
    d = tr.x[:, model.sl_dM]
    if model.coi:
        rel = d
    else:             # the infinite bus fixes the frame: measure from the COI as ANDES is
        J = sc.p_post[model.param_index("gfm.J")]
        rel = d - (d @ J / J.sum())[:, None]
    return tr.t, rel, tr


def unstable_andes(case, bus, t_c, slack_machine, t_end=10.0, trip=None):
    """True/False, or None where ANDES's integrator stopped before an angle had turned by
    pi/2 (a stop after that, as the angles run away, is counted unstable: measured on bus 16,
    ANDES stops at 92 deg (t_c 0.25 s) and 134 deg (0.18 s), energyfn slips at both)."""
    t, rel, ok, wall = andes_run(case, bus, t_c, t_end, slack_machine, trip)
    k0 = np.searchsorted(t, 0.0)
    dev = np.max(np.abs(rel[k0:] - rel[k0]))
    if not ok:
        return (True if dev > np.pi / 2 else None), float(t[-1])
    return bool(dev > SLIP), float(t[-1])


def unstable_scipy(case, bus, t_c, t_end=10.0, trip=None):
    """The independent classical-machine simulation of tests/test_slack_machine.py (pypower
    power flow and Y-bus, absolute angles, scipy DOP853), machine slack only."""
    sys.path.insert(0, str(ROOT / "tests"))
    from test_slack_machine import pypower_classical

    times = np.linspace(t_c + 1e-9, t_end, 2000)
    d, J, d0 = pypower_classical(case, bus, t_c, t_end, times, z_f=1j * XF, trip=trip)
    rel = d - (d @ J / J.sum())[:, None]
    rel0 = d0 - d0 @ J / J.sum()               # the pre-fault SEP: 2 pi from it is a slip
    return bool(np.any(np.abs(rel - rel0) > SLIP))


def bisect(unstable, lo=0.0, hi=1.0, tol=1e-3):
    n = 0
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        u = unstable(mid)
        n += 1
        if u is None:
            return None, n
        lo, hi = (lo, mid) if u else (mid, hi)
    return lo, n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--faults", default="16,4,25,16/16-17")
    ap.add_argument("--no-cct", action="store_true")
    ap.add_argument("--genrou", action="store_true",
                    help="ANDES's PSS/E grids with GENROU against the classical reduction")
    ap.add_argument("--grids", default="kundur:8,ieee14:4,npcc:21")
    a = ap.parse_args(argv)
    try:
        import andes  # noqa: F401
    except ImportError:
        print("ANDES is not installed (pip install andes): nothing to compare")
        return 0
    if a.genrou:
        return genrou_main(a.grids)
    import energyfn
    from energyfn.data.contingencies import bus_fault_name, trip_fault_name
    from energyfn.simulation.options import Outcome, SimOptions
    from energyfn.simulation.scenario import scenario
    from energyfn.simulation.simulate import Simulator

    print("| slack | fault | max angle difference (deg), 5 s, t_c 0.1 | energyfn 5 s run (s, warm) "
          "| ANDES 5 s run (s) | CCT energyfn (s) | CCT ANDES (s) | difference (ms) "
          "| CCT wall energyfn / ANDES (s) | CCT scipy reference (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for kind in ("infinite_bus", "machine"):
        case = energyfn_case(kind)
        model = energyfn.build_model(case)
        sim = Simulator(model, options=SimOptions(rtol=1e-9, atol=1e-10))
        for spec in a.faults.split(","):
            bus, _, tr_ = spec.partition("/")
            bus, trip = int(bus), (tuple(int(x) for x in tr_.split("-")) if tr_ else None)
            name = trip_fault_name(bus, *trip, None) if trip else bus_fault_name(bus)
            sc = scenario(model, f"{name}:z={XF}j")
            energyfn_run(model, sim, sc, 0.1, 5.0)                     # warm-up
            t0 = time.perf_counter()
            t, rel, tr = energyfn_run(model, sim, sc, 0.1, 5.0)
            w_e = time.perf_counter() - t0
            ta, rela, ok, w_a = andes_run(case, bus, 0.1, 5.0, kind == "machine", trip)
            if ok:
                k = (ta >= 0.1 + 1e-9)
                ours = np.array([np.interp(ta[k], t, rel[:, i]) for i in range(rel.shape[1])]).T
                diff = f"{np.rad2deg(np.max(np.abs(ours - rela[k]))):.4f}"
            else:
                diff = (f"ANDES failed at t = {ta[-1]:.3f} s (energyfn: {tr.outcome.value}, "
                        f"swing {np.rad2deg(np.ptp(rel, axis=0).max()):.1f} deg)")
            label = f"bus {bus}, trip {trip[0]}-{trip[1]}" if trip else f"bus {bus}"
            row = [kind, label, diff, f"{w_e:.3f}", f"{w_a:.2f}"]
            if a.no_cct:
                row += ["-"] * 4
            else:
                # one bisection for every tool, [0, 1] s to 1 ms: stability is not monotone
                # in t_c on multi-swing cases (machine slack, bus 16: stable at 0.472 s,
                # a slip at 0.4725 s, stable again at 0.475 s, in energyfn and in scipy), so
                # different brackets may end on different edges
                t0 = time.perf_counter()
                # (a slip is the criterion in every tool: energyfn's own CCT also asks a
                # return to the SEP, which a lightly damped 10 s run may not show)
                c_e = bisect(lambda tc: sim.run(sc, tc, 10.0, with_energy=False).outcome
                             == Outcome.pole_slip)[0]
                w_ce = time.perf_counter() - t0
                t0 = time.perf_counter()
                fail = {}

                def u_andes(tc):
                    u, t_stop = unstable_andes(case, bus, tc, kind == "machine", trip=trip)
                    if u is None:
                        fail.update(tc=tc, t=t_stop)
                    return u

                c_a, _ = bisect(u_andes)
                w_ca = time.perf_counter() - t0
                dd = "n/a" if c_a is None or c_e is None else f"{1e3 * abs(c_e - c_a):.2f}"
                c_s = bisect(lambda tc: unstable_scipy(case, bus, tc, trip=trip))[0] \
                    if kind == "machine" else None
                row += [f"{c_e:.4f}" if c_e is not None else "none",
                        f"{c_a:.4f}" if c_a is not None else
                        f"ANDES failed (at t_c = {fail['tc']:.4f} s: stopped at t = "
                        f"{fail['t']:.3f} s)", dd, f"{w_ce:.2f} / {w_ca:.1f}",
                        "-" if c_s is None else f"{c_s:.4f}"]
            print("| " + " | ".join(row) + " |", flush=True)
    return 0


# --------------------------------------------------------------------------------------
# GENROU rows: ANDES's PSS/E grids
PSSE_GRIDS = {"kundur": ("kundur/kundur.raw", "kundur/kundur_full.dyr"),
              "ieee14": ("ieee14/ieee14.raw", "ieee14/ieee14.dyr"),
              "npcc": ("npcc/npcc.raw", "npcc/npcc_full.dyr")}
T_POST = 5.0          # s after clearing: a slip within it is unstable, in both tools


def _dyr_subset(src: Path, dest: Path, drop) -> Path:
    """``src`` without the records whose kind (energyfn.data.io.psse's table) is in ``drop``
    ({"exciter", "governor", "stabiliser", "event", ...})."""
    from energyfn.data.io.psse import _IGNORED, _dyr_records

    text = src.read_text()
    lines = text.splitlines()
    keep = []
    for line0, rec in _dyr_records(text):
        model = rec.replace("'", " ").split()[1].upper()
        if _IGNORED.get(model) in drop:
            continue
        end = line0
        while "/" not in lines[end - 1]:          # the record's lines, to its '/'
            end += 1
        keep += lines[line0 - 1:end]
    dest.write_text("\n".join(keep) + "\n")
    return dest


def genrou_andes_unstable(raw: Path, dyr: Path, bus: int, t_c: float):
    """True/False (a slip within T_POST after clearing), or None where ANDES's integrator
    stopped before an angle had turned by pi/2 from the centre of inertia."""
    import andes

    andes.config_logger(stream_level=50)
    ss = andes.load(str(raw), addfile=str(dyr), setup=False, no_output=True,
                    default_config=True)
    ss.add("Fault", {"bus": bus, "tf": 1.0, "tc": 1.0 + t_c, "xf": XF, "rf": 0.0})
    ss.setup()
    ss.PQ.config.p2p, ss.PQ.config.p2z = 0.0, 1.0        # constant-impedance loads
    ss.PQ.config.q2q, ss.PQ.config.q2z = 0.0, 1.0
    ss.PFlow.config.tol = 1e-10
    ss.PFlow.run()
    ss.TDS.config.tf = 1.0 + t_c + T_POST
    ss.TDS.config.tstep = 1 / 240
    ss.TDS.config.no_tqdm = 1
    ss.TDS.config.criteria = 0
    ok = ss.TDS.run()
    ts = np.asarray(ss.dae.ts.t)
    mdls = [m for m in (ss.GENROU, ss.GENCLS) if m.n]
    d = np.hstack([np.asarray(ss.dae.ts.x[:, m.delta.a]) for m in mdls])
    M = np.concatenate([m.M.v * m.Sn.v / ss.config.mva for m in mdls])
    rel = d - (d @ M / M.sum())[:, None]
    dev = np.max(np.abs(rel - rel[np.searchsorted(ts, 0.999)]))
    if not (ok and ts[-1] >= 1.0 + t_c + T_POST - 1e-6):
        return True if dev > np.pi / 2 else None
    return bool(dev > SLIP)


def genrou_energyfn(raw: Path, dyr: Path, damping: str, d: Path):
    import energyfn
    from energyfn.network.machines import (case_toml, damping_choice, damping_overrides,
                                           load_case)

    mode, value = damping_choice(damping, str(dyr), False)
    args = dict(machines=True, dyr=str(dyr), slack_kind="machine")
    p = d / f"{raw.stem}_{damping}.toml"
    p.write_text(case_toml(str(raw), damping="dampers" if mode == "dampers" else None, **args))
    if mode == "dampers":
        c = load_case(p)
        p.write_text(case_toml(str(raw), overrides=damping_overrides(c, mode, value),
                               **args))
    case = load_case(p)
    return case, energyfn.build_model(case)


def genrou_main(grids: str) -> int:
    import andes

    from energyfn.simulation.options import Outcome, SimOptions
    from energyfn.simulation.scenario import scenario
    from energyfn.simulation.simulate import Simulator

    cases = Path(andes.__file__).parent / "cases"
    d = Path(tempfile.mkdtemp())
    print("| grid | fault | ANDES GENROU, const. E_fd, P_m | ANDES GENROU + exc. + gov. "
          "| energyfn classical + damper D | classical undamped | gap damped / undamped vs "
          "const. E_fd (ms) | gap damped / undamped vs exc. + gov. (ms) | damper D (MBASE) "
          "| wall energyfn / ANDES (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for spec in grids.split(","):
        name, bus = spec.split(":")
        bus = int(bus)
        raw = cases / PSSE_GRIDS[name][0]
        full = cases / PSSE_GRIDS[name][1]
        const = _dyr_subset(full, d / f"{name}_genrou.dyr",
                            {"exciter", "governor", "stabiliser", "compensator", "event"})
        ctrl = _dyr_subset(full, d / f"{name}_ctrl.dyr", {"stabiliser", "event"})
        t0 = time.perf_counter()
        ours, D = {}, {}
        for damping in ("dampers", "data"):
            case, model = genrou_energyfn(raw, full, damping, d)
            sim = Simulator(model, options=SimOptions(rtol=1e-9, atol=1e-10))
            sc = scenario(model, f"bus{bus}:z={XF}j")
            ours[damping] = bisect(lambda tc: sim.run(sc, tc, tc + T_POST, with_energy=False)
                                   .outcome == Outcome.pole_slip, tol=2e-3)[0]
            D[damping] = [g.D * case.base.S_base / g.mbase for g in case.gfm
                          if g.kind == "machine"]
        # the range over the machines the dampers changed (GENCLS keep the data's D)
        raised = [a for a, b in zip(D["dampers"], D["data"]) if a != b]
        Ds = f"{min(raised):.2f}-{max(raised):.2f}" if raised else "none"
        w_e = time.perf_counter() - t0
        t0 = time.perf_counter()
        ref = {k: bisect(lambda tc: genrou_andes_unstable(raw, f, bus, tc), tol=2e-3)[0]
               for k, f in (("const", const), ("ctrl", ctrl))}
        w_a = time.perf_counter() - t0

        def cell(x):
            return "ANDES failed" if x is None else f"{x:.3f}"

        def gap(a, b):
            return "n/a" if a is None or b is None else f"{1e3 * (a - b):+.0f}"

        print(f"| {name} | bus {bus} | {cell(ref['const'])} | {cell(ref['ctrl'])} | "
              f"{cell(ours['dampers'])} | {cell(ours['data'])} | "
              f"{gap(ours['dampers'], ref['const'])} / {gap(ours['data'], ref['const'])} | "
              f"{gap(ours['dampers'], ref['ctrl'])} / {gap(ours['data'], ref['ctrl'])} | "
              f"{Ds} | {w_e:.1f} / {w_a:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
