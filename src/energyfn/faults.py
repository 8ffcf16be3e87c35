"""Disturbances as data (ANDES style).

A fault is applied at t = 0 from the pre-fault SEP and cleared at t_c. After clearing the
network returns to its pre-fault state, unless the fault says otherwise (a line outage stays
out). Each fault knows only what it changes; :mod:`energyfn.network` turns it into reduced
matrices and :mod:`energyfn.simulate` into segments.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SlackVoltageSag:
    """The infinite-bus voltage U_g drops to ``U_fault`` during the fault."""

    U_fault: float = 0.0
    name: str = "slack_voltage_sag"

    kind = "slack_voltage"


@dataclass(frozen=True)
class BusFault:
    """Three-phase short circuit at original bus ``bus`` through ``z_f`` (complex p.u.).

    ``z_f = 0`` is a bolted fault, handled exactly by grounding the bus. With ``trip =
    (from_bus, to_bus)`` the fault is cleared by tripping that branch (fault-and-trip): the
    post-fault network lacks it and has its own SEP.
    """

    bus: int
    z_f: complex = 0j
    name: str = "bus_fault"
    trip: tuple[int, int] | None = None

    kind = "bus"


@dataclass(frozen=True)
class LineOutage:
    """The in-service branch(es) between ``from_bus`` and ``to_bus`` trip at t = 0 and stay out."""

    from_bus: int
    to_bus: int
    name: str = "line_outage"

    kind = "line_outage"


Fault = SlackVoltageSag | BusFault | LineOutage
