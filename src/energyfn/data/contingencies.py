"""Contingency names, built and parsed in one place: ``busB`` (a bolted fault at bus B),
``faultB_tripA-C`` (a fault at B, an end of branch A-C, cleared by tripping it) with
``cN`` for one of parallel circuits, and an optional ``:z=`` fault impedance. `energyfn
screen` gives its contingencies these names, and every command accepts them."""

from __future__ import annotations

import re

from .case import Case, TripError
from .faults import BusFault, Fault, trip_label

DEVICE_ZF = 0.01j     # a bolted fault cannot ground an inverter's own terminal
_NAME = re.compile(r"^(?:bus(?P<bus>\d+)|fault(?P<fb>\d+)_trip(?P<a>\d+)-(?P<b>\d+)"
                   r"(?:c(?P<ckt>[^:\s]+))?)(?::z=(?P<z>[^:]+))?$")


def bus_fault_name(bus: int) -> str:
    """``busB``: the name of a fault at bus B."""
    return f"bus{bus}"


def trip_fault_name(bus: int, a: int, b: int, circuit: str | None) -> str:
    """``faultB_tripA-C`` (``...cN`` for one of parallel circuits): a fault at bus B cleared
    by tripping branch A-C."""
    return f"fault{bus}_{trip_label(a, b, circuit)}"


def device_zf(case: Case, bus: int, z_f: complex = 0j) -> complex:
    """A bolted fault at a bus that holds a GFL inverter goes through DEVICE_ZF instead."""
    dev = {d.bus for d in (*case.gfl, *case.gfm)}
    return DEVICE_ZF if (bus in dev and z_f == 0) else z_f


def fault_by_name(case: Case, name: str) -> Fault | None:
    """``bus7``, ``fault4_trip4-5``, with an optional impedance ``bus7:z=0.01j`` or
    ``:z=0.001+0.01j`` (p.u.): the contingency, checked against the network; None if the
    name is not of that form."""
    from ..errors import ParameterError

    mt = _NAME.match(name.strip())
    if mt is None:
        return None
    bus = int(mt.group("bus") or mt.group("fb"))
    try:
        z = complex(mt.group("z").replace("i", "j")) if mt.group("z") else 0j
    except ValueError:
        raise ParameterError(f"fault {name!r}: z= needs a complex impedance such as 0.01j or "
                             f"0.001+0.01j, got {mt.group('z')!r}") from None
    if z.real < 0:
        raise ParameterError(f"fault {name!r}: the fault resistance must be >= 0")
    buses = set(case.network.bus.tolist())
    if bus not in buses:
        raise ParameterError(f"fault {name!r}: the network has no bus {bus}")
    if bus == case.slack.bus and case.slack.infinite:
        raise ParameterError(f"fault {name!r}: bus {bus} is the slack (an ideal source)")
    if bus in {g.bus for g in case.gfm}:
        raise ParameterError(f"fault {name!r}: not assessable (an ideal GFM source or a "
                             f"machine's internal bus holds bus {bus})")
    trip, ckt = None, mt.group("ckt")
    if mt.group("a"):
        trip = (int(mt.group("a")), int(mt.group("b")))
        try:
            case.network.trip_mask(*trip, ckt)
        except TripError as exc:
            raise ParameterError(f"fault {name.strip()}: {exc}") from None
        if bus not in trip:
            raise ParameterError(f"fault {name!r}: the fault must be at an end of the tripped "
                                 f"branch {trip[0]}-{trip[1]}")
    return BusFault(bus, device_zf(case, bus, z), name=name.strip(), trip=trip, circuit=ckt)
