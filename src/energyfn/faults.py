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

    def describe(self) -> str:
        return f"slack voltage drops to {self.U_fault:g} p.u."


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

    def describe(self) -> str:
        z = "bolted" if self.z_f == 0 else f"through z_f = {_complex(self.z_f)} p.u."
        out = f"fault at bus {self.bus}, {z}"
        return out + (f", cleared by tripping {self.trip[0]}-{self.trip[1]}" if self.trip
                      else "")


@dataclass(frozen=True)
class LineOutage:
    """The in-service branch(es) between ``from_bus`` and ``to_bus`` trip at t = 0 and stay out."""

    from_bus: int
    to_bus: int
    name: str = "line_outage"

    kind = "line_outage"

    def describe(self) -> str:
        return f"line {self.from_bus}-{self.to_bus} trips"


def _complex(z: complex) -> str:
    z = complex(z)
    if z.real == 0:
        return f"j{z.imag:g}"
    return f"{z.real:g}{'+' if z.imag >= 0 else '-'}j{abs(z.imag):g}"


Fault = SlackVoltageSag | BusFault | LineOutage
