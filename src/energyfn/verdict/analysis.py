"""The stability verdict of one fault for every clearing time: V_cr by the criterion and the
first exit of the fault-on trajectory. The three concerns live one per module:

* :mod:`energyfn.verdict.faulton` -- the dense fault-on trajectory and its first exit (C10);
* :mod:`energyfn.verdict.exitpoint` -- the exit point and the controlling UEP (C14);
* :mod:`energyfn.analysis.certificate` -- the certified neighbourhood of the post-fault SEP
  (C11), and :mod:`energyfn.verdict.confirm` -- the confirmation by simulation (C11, C17).

:func:`analyse_fault` is the one entry point; the names of those modules are re-exported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..tolerances import REACHED_TIME, SAME_INSTANT
from ..analysis.certificate import LocalCertificate, local_certificate
from .confirm import Confirmation, confirm
from ..conventions import CRITERIA, DEFAULT_CRITERION
from ..analysis.critical import CriticalEnergy, critical_energy
from ..analysis.energy import EnergyFunction
from ..analysis.equilibria import wrap
from ..errors import ParameterError, in_words, one_of
from .exitpoint import EXIT_TOL, BasinTest, ControllingUEP, controlling_uep
from .faulton import Exit, FaultOn, fault_on, first_exit
from .status import ExitReason, Verdict
from ..simulation.options import T_CLEAR_MAX
from ..simulation.scenario import Scenario
from ..simulation.simulate import Simulator

FAULT_ON_MAX = 1.5 * T_CLEAR_MAX    # the longest fault-on trajectory a verdict integrates (s):
#                                   1.5 t_c at the longest t_c (C10)

@dataclass(frozen=True)
class FaultAnalysis:
    """Energy analysis of one fault: V_cr by ``criterion``, the dense fault-on trajectory and
    its first exit. ``predicted(t_c)`` is the energy verdict for every clearing time."""

    fault: object
    scenario: Scenario
    energy: EnergyFunction
    criterion: str
    V_cr: float | None              # None: uncertified (see messages)
    source: str | None              # which candidate V_cr is: "cuep", "pebs", "uep" or
    #                                 "boundary" (pebs-cuep: the smaller of its own two)
    critical: CriticalEnergy | None  # the fault-independent candidates (None: not needed,
    #                                  the controlling UEP was found)
    cuep: ControllingUEP | None
    fault_on: FaultOn
    exit: Exit | None
    messages: tuple[str, ...] = ()
    reason: str | None = None       # uncertified: why, in one line (None when certified)
    # the first exit at the exit point's energy where pebs-cuep took the lower CUEP level
    # (C14): a confirmation is tried up to there (None: the same as ``exit``)
    proof_exit: Exit | None = None

    @property
    def certified(self) -> bool:
        return self.V_cr is not None

    @property
    def cct_energy(self) -> float | None:
        """The energy CCT t_exit; None when uncertified or when no exit was found."""
        return self.exit.t if self.exit is not None else None

    def predicted(self, t_clear: float) -> Verdict:
        return self._by(self.exit, t_clear)

    def _by(self, ex: Exit | None, t_clear: float) -> Verdict:
        if not self.certified:
            return Verdict.uncertified
        if ex.t is None:
            return Verdict.stable if t_clear <= ex.t_end else Verdict.uncertified
        return Verdict.stable if t_clear < ex.t else Verdict.not_proved_stable

    @property
    def widest_exit(self) -> Exit | None:
        """The exit a confirmation is tried up to: ``proof_exit`` where there is one."""
        return self.proof_exit if self.proof_exit is not None else self.exit

    def worth_confirming(self, t_clear: float) -> bool:
        """confirm="auto"'s rule (C16): a post-fault run is tried unless the fault-on
        trajectory has left the widest estimate of the fault's own by t_c. A proof rests
        on the run alone, so it may be tried where the energy verdict (the lower level)
        does not say stable."""
        return self._by(self.widest_exit, t_clear) is not Verdict.not_proved_stable

    def V_max(self, t_clear: float) -> float:
        """max V(x_f(t)) over the samples of [0, t_c]."""
        fo = self.fault_on
        k = int(np.searchsorted(fo.t, t_clear + SAME_INSTANT, side="right"))
        return float(np.max(fo.energy.upto(k)[0]))


def analyse_fault(sim: Simulator, sc: Scenario, E: EnergyFunction,
                  criterion: str = DEFAULT_CRITERION, *, t_max: float = 2.0,
                  critical: CriticalEnergy | None = None,
                  search_cuep: bool = True, exit_tol: float = EXIT_TOL,
                  fallback: bool = True) -> FaultAnalysis:
    """V_cr by ``criterion`` ("cuep": the fault's controlling UEP, "pebs": the potential
    energy at the fault-on trajectory's exit point, both falling back to the closest UEP with
    a message; "pebs-cuep": the smaller of those two where both exist, the one that exists
    otherwise (said), the closest UEP where neither; "uep": the closest UEP inside Omega;
    "min": eq. (39) literally), and the first exit of the fault-on trajectory (up to
    ``t_max``) from the certified estimate.
    ``search_cuep=False`` skips the controlling UEP where the criterion does not use it
    (pebs: then ``cuep.eq`` and ``cuep.V`` are None; a screen at scale saves its two
    reduced-flow runs and Newton solves). ``exit_tol``: the exit point's time is bisected
    to it (s; C14). ``fallback=False``: where pebs, cuep or pebs-cuep find no level of
    their own and ``critical`` is not given, the closest UEP (C8) is not searched and the
    analysis is uncertified, with the reason (the screen's kappa rule, C25: at scale that
    search costs several reference runs)."""
    if criterion not in CRITERIA:
        raise ParameterError(f"unknown criterion {criterion!r}; use one of {one_of(CRITERIA)}")
    if not (np.isfinite(t_max) and 0 < t_max <= FAULT_ON_MAX):
        raise ParameterError(f"the fault-on horizon t_max = {t_max:g} s must lie in (0, "
                             f"{FAULT_ON_MAX:g}] s (1.5 times the longest clearing time, "
                             f"{T_CLEAR_MAX:g} s)")
    model = sim.model
    msgs: list[str] = []
    _check_critical(critical, sc, E)

    def fixed():
        """The fault-independent candidates (dOmega only where it is used)."""
        return critical or critical_energy(model, sc.sep_post,
                                           "min" if criterion == "min" else "uep", energy=E,
                                           boundary=None)

    ce = cu = skipped = None        # skipped: fallback=False and no level of its own
    with_ce = False                 # ce's messages are among msgs (they say why, C11)
    if criterion in ("cuep", "pebs", "pebs-cuep"):
        basin = BasinTest(model, sc.sep_post)
        # pebs: V_cr = V(delta_exit, 0) <= V(x_f(t_exit)) (the kinetic terms are >= 0), so
        # the first exit comes no later than the exit point, and the trajectory is not needed
        # beyond the chunk whose end left the basin (the scan's first failure is at or
        # before it: the same exit point as on the whole trajectory); where that does not
        # settle it (a fallback V_cr, no exit found), the whole trajectory is integrated;
        # pebs-cuep's V_cr is <= V(delta_exit, 0) too: cut as for pebs
        fo = fault_on(sim, sc, E, t_max, until=None if criterion == "cuep" else basin.left)
        cu = controlling_uep(sim, sc, E, fo, basin=basin, tol=exit_tol,
                             search=search_cuep or criterion != "pebs")
        v, own, note, missing = _own_level(criterion, cu)
        if v is not None and v > 0:
            V_cr, source = v, own
            ce = critical
            msgs += note
        elif not fallback and critical is None:
            skipped = f"{missing}, and the closest-UEP level (C8) is not searched: uncertified"
            V_cr = source = None
            msgs.append(skipped)
        else:
            ce, with_ce = fixed(), True
            msgs += list(ce.messages) + [f"{missing}: V_cr falls back to the closest-UEP "
                                         f"candidate"]
            V_cr, source = ce.value, "uep" if ce.V_uep is not None else "boundary"
    else:
        ce, with_ce = fixed(), True
        msgs += list(ce.messages)
        fo = fault_on(sim, sc, E, t_max, stop_V=ce.value)
        V_cr, source = ce.value, ce.active if criterion == "min" else (
            "uep" if ce.V_uep is not None else "boundary")
    why = skipped
    # said: an uncertified V_cr is already explained among msgs (critical_energy says so
    # whenever it gives no value; its SEP-outside-Omega message is the one below)
    said = (with_ce and ce.value is None) or skipped is not None
    if E.fns.kind == "tef" and E.sep_min_curvature <= 0:
        msgs.append(f"the transient energy function has no strict minimum at the SEP "
                    f"(smallest curvature {E.sep_min_curvature:.3g}): no certificate")
        why = ("the transient energy function has no minimum at the post-fault operating "
               "point (the symmetric part of its stiffness is not positive definite)")
        V_cr, said = None, True
    if model.n and E.lambda_min(sc.sep_post.delta) <= 0:
        if not (with_ce and ce.sep_lambda_min is not None and ce.sep_lambda_min <= 0):
            msgs.append("the SEP lies outside Omega (lambda_min(M(delta^s)) <= 0): no "
                        "certificate")
        why = ("the post-fault operating point lies outside the damping region Omega (the "
               "PLL damping is not positive there)")
        V_cr, said = None, True
    if V_cr is None and why is None:
        cands = [c for c in (cu.V if cu else None, cu.V_exit if cu else None,
                             ce.V_uep if ce else None, ce.V_boundary if ce else None)
                 if c is not None]
        if cands and max(cands) <= 0:
            why = _negative_energy(E.fns.kind, max(cands))
        elif not cands:
            why = ("no critical point found: neither an exit point of the fault-on trajectory "
                   "nor an unstable equilibrium of the post-fault grid")
    if V_cr is not None and V_cr <= 0:
        msgs.append(f"V_cr = {V_cr:.4g} <= 0 certifies nothing: uncertified")
        why = _negative_energy(E.fns.kind, V_cr)
        V_cr, said = None, True
    if V_cr is None:
        source = None
        why = why or "no positive critical energy"
        if not said:
            msgs.append("no positive V_cr: uncertified")
    # Omega at the state where V_cr is the fault's own (pebs, cuep, and pebs-cuep, whose
    # source is then "pebs" or "cuep"; C10), as the paper has
    # it where V_cr is fault-independent (uep, min, and a pebs or cuep that fell back to the
    # closest UEP: there Omega bounds the region the closest UEP's level is taken over; at
    # the state, tef:uep false stable 79 -> 157 in the audit)
    at_state = source in ("pebs", "cuep")
    ex = first_exit(fo, V_cr, at_state=at_state) if V_cr is not None else None
    if ex is not None and criterion in ("pebs", "pebs-cuep") and \
            fo.t[-1] < t_max - REACHED_TIME and \
            (not at_state or ex.reason is ExitReason.none) and basin.left(fo.x[-1]):
        fo = fault_on(sim, sc, E, t_max)
        ex = first_exit(fo, V_cr, at_state=at_state)
    if ex is not None and ex.reason is ExitReason.none:
        msgs.append(ex.message)
    wide = _proof_exit(fo, ex, criterion, source, cu, V_cr)
    return FaultAnalysis(sc.fault, sc, E, criterion, V_cr, source, ce, cu, fo, ex, tuple(msgs),
                         why if V_cr is None else None, wide)


def _check_critical(critical: CriticalEnergy | None, sc: Scenario, E: EnergyFunction) -> None:
    """A critical energy passed in must be of this post-fault SEP and energy function."""
    if critical is not None and critical.sep_x is not None and not np.array_equal(
            critical.sep_x, sc.sep_post.x):
        raise ParameterError("the critical energy passed was computed for another SEP than "
                             f"the post-fault SEP of {in_words(sc.fault)} (a fault-and-trip "
                             f"has its own)")
    if critical is not None and critical.energy_function not in (None, E.fns.kind):
        raise ParameterError(f"the critical energy passed is of the energy function "
                             f"{critical.energy_function!r}, the verdict uses {E.fns.kind!r}")


def _proof_exit(fo: FaultOn, ex: Exit | None, criterion: str, source: str | None,
                cu: ControllingUEP | None, V_cr: float | None) -> Exit | None:
    """Where pebs-cuep took the CUEP's level below the exit point's (C14): the first exit
    at the exit point's level, up to which a confirmation is still tried. It is no earlier
    than ``ex``, on the same stored trajectory (cut where the basin was left, after the
    exit point). None elsewhere (the confirmation follows ``ex``)."""
    if ex is None or criterion != "pebs-cuep" or source != "cuep" or cu is None or \
            cu.V_exit is None or not cu.V_exit > V_cr:
        return None
    return first_exit(fo, cu.V_exit, at_state=True)


def _own_level(criterion: str, cu: ControllingUEP
               ) -> tuple[float | None, str, list[str], str]:
    """(V_cr, source, notes) of the criterion's own candidates (cuep, pebs, pebs-cuep),
    and what is missing where there is none, in words."""
    if criterion == "pebs-cuep":
        v, own, note = _smaller_own(cu)
    else:
        v, own, note = (cu.V if criterion == "cuep" else cu.V_exit), criterion, []
    what = {"cuep": "no controlling UEP", "pebs": "no exit point"}.get(
        criterion, "neither an exit point nor a controlling UEP")
    return v, own, note, f"{what} ({cu.message or 'V <= 0 there'})"


def _smaller_own(cu: ControllingUEP) -> tuple[float | None, str | None, list[str]]:
    """pebs-cuep's V_cr from the fault's own candidates (C14): the smaller of the exit
    point's and the controlling UEP's energies (those > 0) and its source ("pebs" on a tie),
    the one that exists with a message saying so, or None where neither does."""
    own = {k: v for k, v in (("pebs", cu.V_exit), ("cuep", cu.V)) if v is not None and v > 0}
    if not own:
        return None, None, []
    source = min(own, key=own.get)
    if len(own) == 2:
        return own[source], source, []
    miss, have = (("controlling UEP", "the exit point's") if source == "pebs" else
                  ("exit point", "the controlling UEP's"))
    return own[source], source, [f"no {miss} ({cu.message or 'V <= 0 there'}): V_cr is "
                                 f"{have} energy alone"]


def _negative_energy(kind: str, v: float) -> str:
    """Why a V_cr <= 0 certifies nothing, for a grid engineer."""
    if kind == "paper":
        return (f"the energy at the critical point is {v:.3g} <= 0: the paper's V is not "
                f"minimal at the post-fault operating point of this lossy grid (method C4; "
                f"--energy tef is zero and stationary there)")
    return (f"the energy at the critical point is {v:.3g} <= 0: the ray approximation of the "
            f"network losses does not hold out to the critical point of this fault")


__all__ = ["FaultAnalysis", "analyse_fault", "CRITERIA", "DEFAULT_CRITERION", "FaultOn",
           "fault_on", "Exit", "first_exit", "ControllingUEP", "controlling_uep",
           "LocalCertificate", "local_certificate", "Confirmation", "confirm", "wrap"]
