"""Contingency screening.

* :func:`contingency_list`: every bus fault, every fault-and-trip (a fault at one end of a
  line cleared by tripping it; lines whose trip islands a bus are reported and skipped), or
  named faults of the case.
* :func:`screen`: every contingency assessed by energy (the verdict at t_c, each
  energy-stable one confirmed by a short certified post-fault run; or the energy CCT and
  its confirmed value), ranked by margin, the N least secure and every uncertified one confirmed by
  simulation; in-process, or in parallel on Dask (:mod:`.runner`). Rows are written one by
  one to an SQLite store in the output folder (:mod:`.store`), so an interrupted screen
  resumes (``resume=True``) without recomputing or duplicating anything. Each worker builds
  the model once; results do not depend on the number of workers or the order of
  completion. ``method="simulation"``: every contingency simulated instead
  (:func:`simulate_one`), in the same store, cluster and ranking.

The batch assessment (:func:`~.batch.assess_many`) is in :mod:`.batch`, the table in
:mod:`.table`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import EnergyfnError, ParameterError
from ..data.faults import BusFault, Fault
from ..model.model import Model
from ..simulation.options import Outcome
from ..verdict.status import (Basis, Verdict, basis_kind, basis_words, screened_verdict,
                              with_reference_run)
from .runner import connect, run
from .store import NAMING, Store
from .table import ResultTable


# contingencies
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Contingency:
    name: str
    fault: Fault


def contingency_list(case, spec: str, *, z_f: complex = 0j, sample: int | None = None,
                     seed: int = 0) -> tuple[list[Contingency], list[str]]:
    """``bus-faults`` | ``line-trips`` | comma list of the case's fault names.

    Faults are bolted (``z_f``), except at a bus that holds an inverter, where z_f = j0.01
    p.u. (a bolted fault there would short the inverter's own terminal). Returns the
    contingencies and notes (trips that island a bus are skipped, device buses noted).
    ``sample``: that many buses (bus-faults) or lines (line-trips, each faulted at both
    ends), drawn with ``seed`` (the same seed, the same list), in network order."""
    from ..errors import NetworkError
    from ..data.contingencies import (DEVICE_ZF, bus_fault_name, device_zf, fault_by_name,
                                      trip_fault_name)
    from ..data.faults import LineOutage, branch_label
    from ..network.reduction import build_ybus

    net = case.network
    dev = {d.bus for d in (*case.gfl, *case.gfm)}
    # an ideal GFM inverter imposes its voltage at its own bus: a fault there changes
    # nothing in this model (no current limit yet), so it is not assessable, never ranked
    # (a machine's bus is its internal EMF bus behind x'_d, not a network bus at all)
    ideal = {g.bus for g in case.gfm}
    not_assessable = [f"bus {g.bus}: not assessable (" + (
        "a machine's internal EMF bus behind x'_d" if g.kind == "machine" else
        "an ideal GFM voltage source holds the bus; a fault there changes nothing without a "
        "current limit") + ")" for g in sorted(case.gfm, key=lambda g: g.bus)]

    def zf(bus):
        return device_zf(case, bus, z_f)

    if sample is not None and (spec not in ("bus-faults", "line-trips") or sample < 1):
        raise ParameterError("--sample N (N >= 1) draws from bus-faults or line-trips")
    rng = np.random.default_rng(seed)
    if spec == "bus-faults":
        notes = [f"bus {b} holds a GFL inverter: fault through z_f = j{DEVICE_ZF.imag:g} p.u."
                 for b in sorted(dev - ideal) if z_f == 0] + not_assessable
        buses = [int(b) for b in net.bus.tolist()
                 if not (int(b) == case.slack.bus and case.slack.infinite) and int(b) not in ideal]
        if sample is not None and sample < len(buses):
            buses = [buses[i] for i in np.sort(rng.choice(len(buses), sample, replace=False))]
            notes.append(f"a sample of {sample} bus{'es' * (sample != 1)} (seed {seed})")
        return [Contingency(bus_fault_name(b), BusFault(b, zf(b), name=bus_fault_name(b)))
                for b in buses], notes
    if spec == "line-trips":
        out, skipped = [], []
        order = np.arange(net.f_bus.size)
        if sample is not None:        # draw lines in a seeded order until `sample` are valid
            order = rng.permutation(net.f_bus.size)
        lines, ckts, on = [], net.circuits(), net.in_service()
        for k in order:               # each circuit of parallel ones is a line of its own
            if sample is not None and len(lines) >= sample:
                break
            if not on[k]:
                continue
            fb, tb = int(net.f_bus[k]), int(net.t_bus[k])
            ckt = ckts[k] if net.parallel(fb, tb) > 1 else None
            try:                      # the island check looks at what the trip leaves
                build_ybus(case, LineOutage(fb, tb, circuit=ckt))
            except NetworkError as exc:
                skipped.append(f"{branch_label(fb, tb, ckt)} skipped: {exc}")
                continue
            lines.append(int(k))
            for bus in (fb, tb):
                if (bus == case.slack.bus and case.slack.infinite) or bus in ideal:
                    continue
                nm = trip_fault_name(bus, fb, tb, ckt)
                out.append((int(k), Contingency(nm, BusFault(bus, zf(bus), name=nm,
                                                             trip=(fb, tb), circuit=ckt))))
        out = [c for _, c in sorted(out, key=lambda kc: kc[0])]        # network order
        if not out:
            raise ParameterError(f"line-trips: no line trip to screen ({len(skipped)} "
                                 f"in-service lines skipped, their trip islands a bus, and "
                                 f"no assessable end on the others)")
        if sample is not None:
            skipped.append(f"a sample of {len(lines)} line{'s' * (len(lines) != 1)} (seed "
                           f"{seed}), each faulted at "
                           f"both ends where assessable: {len(out)} contingencies")
        return out, skipped + ([f"no fault at GFM or machine-internal buses "
                                f"{', '.join(str(b) for b in sorted(ideal))}: "
                                f"not assessable (an ideal voltage source holds the bus)"]
                               if ideal else [])
    names = [s.strip() for s in spec.split(",") if s.strip()]
    found = {n: case.faults.get(n) or fault_by_name(case, n) for n in names}
    unknown = [n for n, f in found.items() if f is None]
    if unknown or not names:
        raise ParameterError(f"--contingencies: use bus-faults, line-trips, fault names of "
                             f"the case ({', '.join(sorted(case.faults)) or 'none'}) or busN "
                             f"/ faultN_tripA-B(cK); unknown: "
                             f"{', '.join(unknown) if unknown else repr(spec)}")
    return [Contingency(n, found[n]) for n in names], []


# --------------------------------------------------------------------------------------
# the work of one contingency (runs in a worker)
# --------------------------------------------------------------------------------------
_MODELS: dict = {}          # per-process cache: each worker builds a case's model once


def case_key(case) -> str:
    """A digest of everything a model of ``case`` is built from: every network array (buses,
    branch endpoints and data, shunts, loads, generators), the base, the slack, every device
    (bus and parameters) and the variant's parameters."""
    import dataclasses
    import hashlib

    h = hashlib.sha256()
    net = case.network
    for f in dataclasses.fields(net):
        v = getattr(net, f.name)
        h.update(f.name.encode())
        h.update(np.ascontiguousarray(v).tobytes() if isinstance(v, np.ndarray) else
                 repr(v).encode())
    for part in (case.base, case.slack, case.gfl, case.gfm, case.variant_name,
                 sorted(case.param_values().items())):
        h.update(repr(part).encode())
    return h.hexdigest()


def _calibrated() -> str:
    from ..conventions import SCREEN_KAPPA

    return ", ".join(f"{k} {c}" for k, c in SCREEN_KAPPA)


def _model_for(case) -> Model:
    from ..model.model import build_model

    key = case_key(case)
    if key not in _MODELS:
        _MODELS.clear()
        _MODELS[key] = build_model(case)
    return _MODELS[key]


def screen_one(case, cont: Contingency, t_clear: float | None, criterion: str,
               energy: str | None = None, kappa: float | None = None) -> dict:
    """Energy assessment of one contingency: the verdict at t_clear, or the energy CCT.
    At t_clear with ``kappa`` (the screen's rule, C25): no confirmation; an energy-stable
    row with a margin >= kappa is stable (basis screened), any other waits for its
    reference run. Without: every energy-stable verdict is proved or not (``--prove``)."""
    import time

    from ..analysis.energy import energy_function
    from ..simulation.scenario import scenario
    from ..simulation.simulate import Simulator
    from ..threads import limit
    from ..verdict.analysis import analyse_fault

    t0 = time.perf_counter()
    row = {"key": cont.name, "contingency": cont.name, "fault": cont.fault.describe(),
           "t_clear": t_clear, "criterion": criterion, "energy_function": energy}
    with limit(1):
        try:
            model = _model_for(case)
            sim = Simulator(model)
            sc = scenario(model, cont.fault)
            E = energy_function(model, sc.sep_post, kind=energy)
            # the kappa rule (limiters: not calibrated, proved as before); under it a row
            # with no level of the criterion's own is simulated, not given the closest
            # UEP's (C25: at 393 devices that search costs 60-90 s, a reference run 11 s)
            rule = t_clear is not None and kappa is not None and not model.switching
            fa = analyse_fault(sim, sc, E, criterion, search_cuep=False,
                               t_max=max(2.0, 1.5 * (t_clear or 0.0)), fallback=not rule)
            row.update(V_cr=fa.V_cr, V_cr_source=fa.source, certified=fa.certified,
                       cct_energy=fa.cct_energy, exit_reason=fa.exit.reason if fa.exit else None,
                       reason=fa.reason,
                       messages="; ".join(fa.messages))
            if t_clear is not None:
                from ..verdict.assess import assess

                # --prove: every energy-stable verdict confirmed (a certified post-fault
                # run); the kappa rule: none
                a = assess(model, cont.fault, t_clear, confirm_mode="never" if rule else "auto",
                           simulator=sim, analysis=fa)
                row.update(V_tc=a.V_tc, V_max=a.V_max, mu=a.mu,
                           energy_verdict=a.energy_verdict, verdict=a.predicted, basis=a.basis,
                           basis_code=a.basis_code,
                           confirmation=a.confirmation.message if a.confirmation else None)
                if rule:
                    v, b = screened_verdict(a.energy_verdict, _margin(
                        dict(row, verdict=a.energy_verdict), t_clear), kappa)
                    row.update(verdict=v, basis=basis_words(b), basis_code=b)
                if a.predicted is Verdict.uncertified and a.confirmation is not None:
                    # the energy was certified, the simulation did not decide: say why
                    row["reason"] = row["reason"] or f"post-fault simulation: " \
                        f"{a.confirmation.message}"
            elif fa.certified:
                from ..verdict.cct import cct_confirmed

                # (no exit up to t_max: confirmed there, the CCT is above it)
                n: dict = {}
                row["cct_confirmed"] = cct_confirmed(sim, fa, counts=n)
                row["confirmations"] = {"entered": n.get("entered", 0),
                                        "other": n.get("other", 0)}
                # what the row's CCT rests on: a certified post-fault run, or the energy CCT
                # alone where no clearing time could be confirmed
                b = Basis.certified_simulation if row["cct_confirmed"] is not None else \
                    Basis.energy
                row.update(basis=basis_words(b), basis_code=b)
            if t_clear is None and "basis_code" not in row:     # uncertified: no CCT proved
                row.update(basis=basis_words(Basis.energy), basis_code=Basis.energy)
            row["error"] = None
        except EnergyfnError as exc:
            # the reason in words (the row is uncertified because of it); error keeps the
            # failure's kind
            row.update(certified=False, error=f"{type(exc).__name__}: {exc}", reason=str(exc))
    row["seconds_energy"] = time.perf_counter() - t0
    return row


def confirm_one(case, cont: Contingency, t_clear: float | None) -> dict:
    """Simulation of one contingency: the outcome at t_clear of the run the simulated CCT
    judges a clearing time by (:func:`energyfn.verdict.cct.reference_run`: a run neither
    settled nor slipped at 30 s is followed to the confirmation horizon), or the simulated
    CCT."""
    import time

    from ..verdict.cct import cct_simulation, reference_run
    from ..simulation.scenario import scenario
    from ..simulation.simulate import Simulator
    from ..threads import limit

    t0 = time.perf_counter()
    out = {}
    with limit(1):
        try:
            model = _model_for(case)
            sim = Simulator(model, "auto")
            sc = scenario(model, cont.fault)
            if t_clear is not None:
                out["simulated"] = reference_run(sim, sc, t_clear).outcome.value
            else:
                out["cct_simulation"] = cct_simulation(sim, sc, t_max=CCT_T_MAX)[0]
        except EnergyfnError as exc:
            out["simulated_error"] = f"{type(exc).__name__}: {exc}"
    out["seconds_simulation"] = time.perf_counter() - t0
    return out


def simulate_one(case, cont: Contingency, t_clear: float | None) -> dict:
    """A screen by simulation, one contingency: at ``t_clear`` the outcome of the run the
    simulated CCT judges a clearing time by (:func:`energyfn.verdict.cct.reference_run`) and
    its largest angle excursion from the post-fault SEP; without t_c the simulated CCT."""
    import time

    from ..verdict.cct import cct_simulation, reference_run
    from ..simulation.scenario import scenario
    from ..simulation.simulate import Simulator
    from ..verdict.status import Basis, basis_words, outcome_verdict
    from ..threads import limit

    t0 = time.perf_counter()
    row = {"key": cont.name, "contingency": cont.name, "fault": cont.fault.describe(),
           "t_clear": t_clear, "basis": basis_words(Basis.simulation),
           "basis_code": Basis.simulation, "error": None}
    with limit(1):
        try:
            model = _model_for(case)
            sim = Simulator(model, "auto")
            sc = scenario(model, cont.fault)
            if t_clear is None:
                c, n, msg = cct_simulation(sim, sc)
                row.update(cct_simulation=c, simulations=n, reason=msg or None)
            else:
                tr = reference_run(sim, sc, t_clear)
                dev = np.abs(tr.x[:, :model.N] - sc.sep_post.delta).max()
                out = tr.outcome
                row.update(simulated=out.value, max_angle_deg=float(np.degrees(dev)),
                           verdict=outcome_verdict(out), reason=tr.message or None)
        except EnergyfnError as exc:
            row.update(error=f"{type(exc).__name__}: {exc}", reason=str(exc))
    row["seconds_simulation"] = time.perf_counter() - t0
    return row


def _sim_margin(r: dict, t_clear) -> float:
    """Larger is more secure; -inf when undecided or failed. With t_c, the form of TSAT's
    transient stability index, (360 - d) / (360 + d) with d the largest angle excursion
    from the post-fault SEP in degrees (a slip: d >= 360, margin <= 0); without t_c the
    simulated CCT (+inf: stable at the largest t_c tried)."""
    if r.get("error"):
        return -np.inf
    if t_clear is None:
        c = r.get("cct_simulation")
        return np.inf if c is None else float(c)
    if r.get("verdict") == Verdict.undecided:
        return -np.inf
    d = float(r["max_angle_deg"])
    m = (360.0 - d) / (360.0 + d)
    return min(m, 0.0) if r.get("verdict") == Verdict.unstable else m


# the screen
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ScreenResult:
    ranking: ResultTable
    skipped: tuple[str, ...]
    out: Path
    computed: int                    # rows computed in this call (0 on a complete resume)
    confirmed: int                   # rows with a simulated outcome or CCT (their cells)
    messages: tuple[str, ...] = field(default_factory=tuple)
    energy_function: str | None = "paper"      # None: a screen by simulation
    method: str = "energy"
    simulation_failed: int = 0       # confirmations that failed (their cells are empty)
    kappa: float | None = None       # the margin threshold applied (C25); None: --prove,
    #                                  --cct, or a screen by simulation

    @property
    def by_basis(self) -> dict[str, int]:
        """Rows per basis kind (proved, simulated, screened, energy alone); a CCT row is
        proved where its confirmed CCT is."""
        out: dict[str, int] = {}
        for r in self.ranking.rows:
            if r.get("basis_code"):
                k = basis_kind(r["basis_code"])
                out[k] = out.get(k, 0) + 1
        return out

    def to_dict(self) -> dict:
        return {"out": str(self.out), "computed": self.computed, "confirmed": self.confirmed,
                "simulation_failed": self.simulation_failed,
                "energy_function": self.energy_function, "method": self.method,
                "kappa": self.kappa, "by_basis": self.by_basis,
                "skipped": list(self.skipped), "ranking": list(self.ranking.rows)}


METHODS = ("energy", "simulation")
RANK_COLUMNS = ("rank", "contingency", "margin", "margin_note", "reason", "predicted", "basis",
                "basis_code",
                "energy_verdict", "V_cr",
                "V_cr_source", "mu", "V_tc", "cct_energy", "cct_confirmed", "exit_reason",
                "simulated", "max_angle_deg", "cct_simulation", "error", "seconds_energy",
                "seconds_simulation", "fault", "simulated_error")


def _margin(r: dict, t_clear) -> float:
    """Larger is more secure; -inf when uncertified. With t_c: the relative time margin to
    the first exit, (t_exit - t_c) / t_c (> 0 stable, < 0 unstable; +inf: no exit found),
    never above 0 when the confirmation found the case unstable; without t_c: the confirmed
    CCT (where there is no exit up to t_max, the confirmation at t_max: t_max, or lower
    where that run does not confirm)."""
    if r.get("error") or not r.get("certified"):
        return -np.inf
    t_exit = r.get("cct_energy")
    if t_clear is None:
        c = r.get("cct_confirmed")
        return float(c) if c is not None else -np.inf
    m = np.inf if t_exit is None else (
        (float(t_exit) - t_clear) / t_clear if t_clear > 0 else np.inf)
    if r.get("verdict") in (Verdict.unstable, Verdict.not_proved_stable):   # (a stored
        # row's verdict is a str)
        m = min(m, 0.0)
    elif r.get("verdict") == Verdict.uncertified:
        m = -np.inf
    return m


def screen(case, contingencies, out, *, t_clear: float | None = None,
           criterion: str | None = None, confirm: int = 0, workers: int = 1,
           scheduler: str | None = None, resume: bool = False,
           on_progress: Callable[[str, int, int], None] | None = None,
           stop_after: int | None = None, energy: str | None = None,
           sample: int | None = None, seed: int = 0, method: str = "energy",
           prove: bool = False) -> ScreenResult:
    """Screen ``contingencies`` (a spec string for :func:`contingency_list`, or a list of
    :class:`Contingency`) of ``case``: the energy verdict at ``t_clear`` (or the energy CCT
    when None), ranked by margin, the ``confirm`` least secure and every uncertified one
    simulated. ``energy``: the energy function (docs/method.md C18; None: the default).
    ``stop_after`` interrupts after that many new rows (tests of resume). ``sample``,
    ``seed``: a seeded sample of the list (:func:`contingency_list`). ``method="simulation"``:
    every contingency simulated instead (:func:`simulate_one`; the baseline a user would
    otherwise run), ranked by the angle-excursion margin at t_c or by the simulated CCT.
    At ``t_clear`` an energy screen applies the kappa rule (C25: a row is stable without a
    simulation only where its energy margin is at least the calibrated kappa, basis
    screened; every other row gets its reference run); ``prove=True`` instead confirms
    every energy-stable row by a certified post-fault run, as ``assess`` does."""
    from ..analysis.energy import PAPER_HINT, check_kind
    from ..conventions import DEFAULT_CRITERION, screen_kappa

    if method not in METHODS:
        raise ParameterError(f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    if method == "simulation" and confirm:
        raise ParameterError("--confirm simulates the least secure rows of an energy screen; "
                             "a screen by simulation simulates every row: leave it out")
    criterion = criterion or DEFAULT_CRITERION
    kind = check_kind(energy)
    if method == "simulation":
        criterion = kind = None
    if kind == "paper":
        case.require_infinite_bus("the paper's V (its terms are written against the infinite "
                                  "bus)", PAPER_HINT)
    if t_clear is not None and not (np.isfinite(t_clear) and t_clear >= 0):
        raise ParameterError(f"--tc must be finite and >= 0, got {t_clear}")
    if workers < 1 or confirm < 0:
        raise ParameterError("--workers must be >= 1 and --confirm >= 0")
    skipped: list[str] = []
    if isinstance(contingencies, str):
        conts, skipped = contingency_list(case, contingencies, sample=sample, seed=seed)
        spec = contingencies + (f" (sample {sample}, seed {seed})" if sample else "")
    else:
        conts = list(contingencies)
        spec = ",".join(c.name for c in conts)
    meta = {"case": case.name, "variant": case.variant_name, "params": case.param_values(),
            "contingencies": spec, "t_clear": t_clear, "criterion": criterion,
            "energy_function": kind, "naming": NAMING}
    kappa = None
    if method == "energy" and t_clear is not None and not prove:
        kappa = screen_kappa(kind, criterion)
        if kappa is None:
            skipped.append(f"the screen's margin threshold kappa is calibrated for the "
                           f"default energy function and criterion ({_calibrated()}) only: "
                           f"every energy-stable row is proved instead, as with --prove")
        else:
            meta["kappa"] = kappa           # (a --prove store reads as before)
    if method != "energy":                  # (an energy screen's store reads as before)
        meta["method"] = method
    if scheduler is not None:               # before the store: a failed connection must
        connect(scheduler).close()          # not leave an empty store behind
    store = Store(Path(out), meta, resume)
    try:
        done = store.done()
        if method == "simulation":
            todo = [(case, c, t_clear) for c in conts if c.name not in done]
        else:
            todo = [(case, c, t_clear, criterion, kind, kappa) for c in conts
                    if c.name not in done]
        count = {"n": 0}

        def got(task, row):
            store.put(task[1].name, row)
            count["n"] += 1
            if on_progress:
                on_progress(method, len(done) + count["n"], len(conts))
            if stop_after is not None and count["n"] >= stop_after:
                raise KeyboardInterrupt("stop_after")

        run(simulate_one if method == "simulation" else screen_one, todo, workers,
             scheduler, got)
        rows = store.done()
        margin = _sim_margin if method == "simulation" else _margin
        order = sorted(conts, key=lambda c: (margin(rows[c.name], t_clear), c.name))
        if method == "simulation":
            return _ranked(rows, {}, order, t_clear, out, skipped, count["n"], None, method)
        # confirmation: the N least secure and every uncertified one; under the kappa
        # rule every row neither screened nor proved stable too (a grid with limiters,
        # where kappa was not calibrated, proves its rows: those stand)
        decided = (Basis.screened, Basis.certified_simulation)
        pick = [c for c in order if _margin(rows[c.name], t_clear) == -np.inf or (
            kappa is not None and rows[c.name].get("basis_code") not in decided)]
        pick += [c for c in order if c not in pick][:confirm]
        cdone = store.done("confirm")
        ctodo = [(case, c, t_clear) for c in pick if c.name not in cdone]
        cnt2 = {"n": 0}

        def got2(task, res):
            store.put(task[1].name, res, "confirm")
            cnt2["n"] += 1
            if on_progress:
                on_progress("simulation", len(cdone) + cnt2["n"], len(pick))

        run(confirm_one, ctodo, workers, scheduler, got2)
        cdone = store.done("confirm")
    finally:
        store.close()
    return _ranked(rows, cdone, order, t_clear, out, skipped, count["n"], kind, method, kappa)


def _ranked(rows, cdone, order, t_clear, out, skipped, computed, kind, method,
            kappa=None) -> ScreenResult:
    """The ranking (least secure first) as a table, written to ranking.csv. At t_c the
    rows not stable come first, then the stable ones, each group in ``order`` (by margin):
    an uncertified row stable by its reference run has no energy margin and heads the
    stable ones, below every row that is not stable."""
    ranking = []
    sim = method == "simulation"
    for c in order:
        r = dict(rows[c.name])
        res = cdone.get(c.name, {})
        r.update(res)
        decided = False             # its reference run gave this row its verdict
        if t_clear is not None and not sim and res.get("simulated") and r.get("verdict"):
            v, b = with_reference_run(
                Verdict(r["verdict"]),
                r.get("basis") == basis_words(Basis.certified_simulation),
                Outcome(res["simulated"]))
            if b is not None:
                r.update(verdict=v, basis=basis_words(b), basis_code=b)
                decided = True
        if t_clear is None and _was_simulated(res) and res.get("cct_simulation") is None:
            # the run at the search's largest t_c was stable: a result, not a blank cell
            r["simulated"] = f"stable at t_c = {CCT_T_MAX:g} s (the largest tried)"
        m = (_sim_margin if sim else _margin)(r, t_clear)
        bad = Verdict.undecided if sim else Verdict.uncertified
        if t_clear is not None:
            # an uncertified row (no margin) takes the verdict of its reference run
            pred = r.get("verdict") if decided or m != -np.inf else bad
        else:
            pred = bad if m == -np.inf else ("simulated" if sim else "certified")
        # a margin is a finite number or null with the reason beside it (JSON has no inf)
        top = "stable at t_max" if sim else "no exit"
        note = top if m == np.inf else (bad if m == -np.inf else None)
        r.update(margin=float(m) if np.isfinite(m) else None, margin_note=note,
                 predicted=pred, reason=_reason(r, pred == bad))
        ranking.append({col: r.get(col) for col in RANK_COLUMNS})
    if t_clear is not None and not sim:
        ranking.sort(key=lambda row: row["predicted"] == Verdict.stable)   # (stable sort)
    for k, row in enumerate(ranking):
        row["rank"] = k + 1
    table = ResultTable(tuple(ranking), RANK_COLUMNS)
    table.to_csv(Path(out) / "ranking.csv")
    # simulated: the rows whose simulation gave an outcome or a CCT (the cells), not the
    # attempts (a contingency that fails before its energy analysis fails its run too)
    n_sim = sum(1 for c in order if _was_simulated(cdone.get(c.name, {})))
    return ScreenResult(table, tuple(skipped), Path(out), computed, n_sim,
                        energy_function=kind, method=method, kappa=kappa,
                        simulation_failed=sum(1 for c in order if
                                              cdone.get(c.name, {}).get("simulated_error")))


CCT_T_MAX = 2.0              # the simulated CCT's largest t_c (cct_simulation's t_max)


def _was_simulated(res: dict) -> bool:
    """A confirmation that produced an outcome (t_c) or a simulated CCT (None: stable at
    the largest t_c tried, still a result)."""
    return not res.get("simulated_error") and ("simulated" in res or "cct_simulation" in res)


def _reason(r: dict, undecided: bool) -> str | None:
    """Why a row is uncertified (undecided), in words: its stored reason, else the error
    that stopped it (without the exception's class name), else its failed simulation's."""
    if r.get("reason") or not undecided:
        return r.get("reason")
    for k in ("error", "simulated_error"):
        if r.get(k):
            text = str(r[k])
            head, sep, rest = text.partition(": ")
            return rest if sep and head.isidentifier() and head.endswith("Error") else text
    return None


@dataclass(frozen=True)
class StoredScreen:
    """What a finished screen's folder says: its inputs and its ranking's contingencies
    (least secure first), for a design run on its worst rows (``optimize --from-screen``)."""

    folder: Path
    case: str
    variant: str | None
    contingencies: str          # the list spec (``line-trips``, or names)
    sample: int | None
    seed: int
    t_clear: float | None
    method: str
    ranked: tuple[str, ...]
    criterion: str | None = None        # the energy screen's (None: by simulation)
    energy: str | None = None
    params: dict | None = None          # the case's parameter values it screened

    def worst(self, n: int) -> list[str]:
        if n < 1:
            raise ParameterError(f"--worst must be >= 1, got {n}")
        return list(self.ranked[:n])


_SAMPLED = re.compile(r"^(.*) \(sample (\d+), seed (-?\d+)\)$")


def read_screen(folder) -> StoredScreen:
    """The inputs and ranking of the screen stored in ``folder`` (results.sqlite and
    ranking.csv, as :func:`screen` writes them); a folder without them is refused."""
    import csv
    import json
    import sqlite3

    folder = Path(folder)
    db, rk = folder / "results.sqlite", folder / "ranking.csv"
    if not db.is_file() or not rk.is_file():
        raise ParameterError(f"{folder}: not a finished screen (results.sqlite and "
                             f"ranking.csv expected; run energyfn screen --out {folder})")
    try:
        con = sqlite3.connect(db)
        meta = json.loads(dict(con.execute("SELECT k, v FROM meta").fetchall())["meta"])
        con.close()
        with rk.open(newline="") as fh:
            ranked = tuple(r["contingency"] for r in csv.DictReader(fh))
        spec, case = meta["contingencies"], meta["case"]
    except (sqlite3.Error, KeyError, ValueError, TypeError) as exc:
        raise ParameterError(f"{folder}: unreadable screen ({exc!r})") from None
    sample, seed = None, 0
    mt = _SAMPLED.match(spec)
    if mt:
        spec, sample, seed = mt.group(1), int(mt.group(2)), int(mt.group(3))
    return StoredScreen(folder, case, meta.get("variant"), spec, sample, seed,
                        meta.get("t_clear"), meta.get("method", "energy"), ranked,
                        meta.get("criterion"), meta.get("energy_function"),
                        meta.get("params"))
