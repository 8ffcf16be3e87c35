"""Typed statuses of the verdict, and the two rules that turn a confirmation or a simulated
outcome into a verdict (as diffrax's ``RESULTS``: control flow asks an enum, never a message).

Every enum is a :class:`enum.StrEnum`: a member *is* its value as a string (``==``, hashing,
JSON, CSV, SQLite and f-strings see the value), so every output stays as it was when these
were plain strings. The words shown to people stay in the messages beside them.

* :func:`confirmation_verdict`: a confirmation by post-fault simulation -> (verdict, basis),
  the one rule of ``assess``, ``validate`` and ``screen``;
* :func:`outcome_verdict`: a simulated outcome -> verdict, the one rule of ``validate``,
  ``screen --method simulation`` and ``Assessment.simulated_verdict``.
"""

from __future__ import annotations

from enum import StrEnum

from ..analysis.certificate import CertificateStatus
from ..simulation.options import STABLE_OUTCOMES, Outcome


class Verdict(StrEnum):
    """A stability verdict: energy, confirmed, or by simulation."""

    stable = "stable"
    unstable = "unstable"
    uncertified = "uncertified"      # the energy method (or its confirmation) did not decide
    undecided = "undecided"          # a simulation neither returned nor slipped (or failed)


class ExitReason(StrEnum):
    """How the fault-on trajectory first leaves the certified estimate (C10)."""

    V_cr = "V_cr"                    # V reaches V_cr
    omega = "omega"                  # leaves the damping region Omega
    slip = "slip"                    # an angle turns by pi during the fault
    none = "none"                    # no exit up to the end of the trajectory


class ConfirmationResult(StrEnum):
    """How a confirmation by post-fault simulation ended (C11, C17)."""

    entered = "entered"                        # reached the proved ellipsoid: stable, a proof
    slipped = "slipped"                        # an angle slipped: unstable
    no_slip = "no_slip"                        # undamped SEP, no slip within the horizon
    horizon = "horizon"                        # neither within the horizon, no re-check tried
    recheck_failed = "recheck_failed"          # an entry the tighter re-run did not confirm
    integration_failed = "integration_failed"  # the post-fault integration failed
    no_proved_region = "no_proved_region"      # nothing proved to enter


class Basis(StrEnum):
    """What a verdict rests on (``Assessment.basis`` holds its words, :func:`basis_words`)."""

    energy = "energy"                          # the energy verdict alone (a heuristic, C11)
    energy_limited = "energy_limited"          # energy says stable, limiters may act (C20)
    certified_simulation = "certified_simulation"
    simulation_slip = "simulation_slip"
    simulation_no_slip = "simulation_no_slip"  # undamped: stable by simulation, not a proof
    simulation_undecided = "simulation_undecided"
    simulation = "simulation"                  # a screen by simulation alone


_CONFIRMED = {ConfirmationResult.entered: (Verdict.stable, Basis.certified_simulation),
              ConfirmationResult.slipped: (Verdict.unstable, Basis.simulation_slip),
              ConfirmationResult.no_slip: (Verdict.stable, Basis.simulation_no_slip)}


def confirmation_verdict(conf) -> tuple[Verdict, Basis]:
    """The verdict a confirmation gives, and its basis: entry into the proved region is
    stable (a proof), a slip unstable, no slip of an undamped system within the horizon
    stable by simulation (C17, not a proof); anything else uncertified."""
    return _CONFIRMED.get(conf.result, (Verdict.uncertified, Basis.simulation_undecided))


_UNSTABLE_OUTCOMES = (Outcome.pole_slip, Outcome.other_equilibrium, Outcome.no_post_fault_sep,
                      Outcome.post_fault_sep_unstable)


def outcome_verdict(outcome: Outcome) -> Verdict:
    """The verdict of a simulated outcome: stable for ``STABLE_OUTCOMES`` (returned to the
    SEP; an undamped run with no slip), unstable for a slip, another equilibrium or no stable
    post-fault SEP, undecided otherwise (a sustained oscillation, a failed integration)."""
    if outcome in STABLE_OUTCOMES:
        return Verdict.stable
    return Verdict.unstable if outcome in _UNSTABLE_OUTCOMES else Verdict.undecided


_BASIS_WORDS = {
    Basis.energy: "energy (heuristic: docs/method.md C11)",
    Basis.energy_limited: "energy alone says stable, but current limiters may act after "
                          "clearing (C20-C22): confirm to decide",
    Basis.certified_simulation: "certified post-fault simulation",
    Basis.simulation_slip: "post-fault simulation (slip)",
    Basis.simulation_undecided: "post-fault simulation undecided",
    Basis.simulation: "simulation",
}


def basis_words(basis: Basis, conf=None) -> str:
    """The basis as ``assess`` reports it (the no-slip one names the confirmation's horizon)."""
    if basis is Basis.simulation_no_slip:
        return f"simulation: no slip within {conf.t:g} s (undamped system; not a proof)"
    return _BASIS_WORDS[basis]


__all__ = ["Verdict", "ExitReason", "CertificateStatus", "ConfirmationResult", "Basis",
           "confirmation_verdict", "outcome_verdict", "basis_words"]
