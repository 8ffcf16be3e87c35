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
    post-fault network lacks it and has its own SEP. ``circuit`` names the tripped one of
    parallel circuits (PSS/E's CKT; None: the only one in service).
    """

    bus: int
    z_f: complex = 0j
    name: str = "bus_fault"
    trip: tuple[int, int] | None = None
    circuit: str | None = None

    kind = "bus"

    def describe(self) -> str:
        z = "bolted" if self.z_f == 0 else f"through z_f = {_complex(self.z_f)} p.u."
        out = f"fault at bus {self.bus}, {z}"
        if self.trip is None:
            return out
        return out + f", cleared by tripping {branch_label(*self.trip, self.circuit)}"


@dataclass(frozen=True)
class LineOutage:
    """The in-service branch between ``from_bus`` and ``to_bus`` trips at t = 0 and stays out;
    ``circuit`` names one of parallel circuits (None: the only one in service)."""

    from_bus: int
    to_bus: int
    name: str = "line_outage"
    circuit: str | None = None

    kind = "line_outage"

    def describe(self) -> str:
        return f"{branch_label(self.from_bus, self.to_bus, self.circuit)} trips"


def trip_label(a: int, b: int, circuit: str | None) -> str:
    """``tripA-B`` or, for one of parallel circuits, ``tripA-BcN`` (contingency names)."""
    return f"trip{a}-{b}" + (f"c{circuit}" if circuit is not None else "")


def branch_label(a: int, b: int, circuit: str | None) -> str:
    """``line A-B``, or ``line A-B circuit N`` for one of parallel circuits."""
    return f"line {a}-{b}" + (f" circuit {circuit}" if circuit is not None else "")


def _complex(z: complex) -> str:
    z = complex(z)
    if z.real == 0:
        return f"j{z.imag:g}"
    return f"{z.real:g}{'+' if z.imag >= 0 else '-'}j{abs(z.imag):g}"


Fault = SlackVoltageSag | BusFault | LineOutage
