"""The parameters a design varies, by the names a designer uses: ``gfm.D`` and ``gfl.KP``
reach the inverters only, machines are ``sg.H`` / ``sgN.D`` (on their own rating, as in
the case file and ``--set``), never through an inverter key."""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..model.model import Model

_SG = re.compile(r"^sg(\d*)\.(H|D)$")


@dataclass(frozen=True)
class DesignParam:
    """One varied parameter: its name (``gfm2.D``, ``sg1.H``), its place in the model's p,
    and ``scale`` = d p[index] / d value (1 for an inverter; S_n/S_base for a machine's D,
    2 S_n/S_base for its H, since J = 2 H S_n/S_base)."""

    name: str
    index: int
    scale: float = 1.0

    def value(self, p) -> float:
        return float(p[self.index]) / self.scale


def design_params(model: Model, keys) -> list[DesignParam]:
    """``["gfm.D", "gfl1.KP", "sg.H"]`` -> one DesignParam per device parameter, in order,
    without repeats. An inverter key that names a machine is refused with its sg name."""
    out: list[DesignParam] = []
    for key in keys:
        key = key.strip()
        got = _machine(model, key) if key.startswith("sg") else _inverter(model, key)
        out += [d for d in got if d.name not in {o.name for o in out}]
    if not out:
        raise ParameterError("no parameters to vary or differentiate")
    return out


def machines(model: Model) -> list[int]:
    """The GFM-block places (0-based, the model's gfmK numbering) that are machines."""
    return [k for k, g in enumerate(model.case.gfm) if g.kind == "machine"]


def _inverter(model: Model, key: str) -> list[DesignParam]:
    mach = machines(model)
    out = []
    for i in model.param_index(key):
        name = model.param_names[i]
        k = _gfm_place(name)
        if k is not None and k in mach:
            if key.split(".")[0] != "gfm":          # numbered: a machine named gfmK
                raise ParameterError(f"{key!r} is the synchronous machine "
                                     f"{model.case.gfm[k].name}; machines are "
                                     f"sg{mach.index(k) + 1}.H and sg{mach.index(k) + 1}.D "
                                     f"(on the machine's rating)")
            continue                                # gfm.D: the inverters only
        out.append(DesignParam(name, i))
    if not out:
        raise ParameterError(f"{key!r} reaches no inverter of this case (its GFM devices are "
                             f"machines: vary sg.H, sg.D)" if key.startswith("gfm") else
                             f"{key!r} reaches no inverter of this case")
    return out


def _machine(model: Model, key: str) -> list[DesignParam]:
    mt = _SG.match(key)
    mach = machines(model)
    if not mt:
        raise ParameterError(f"unknown machine parameter {key!r}; machines have sg.H, sg.D "
                             f"(optionally numbered, e.g. sg2.D)")
    if not mach:
        raise ParameterError(f"{key!r}: the case has no synchronous machines")
    num, attr = mt.group(1), mt.group(2)
    if num and not 1 <= int(num) <= len(mach):
        raise ParameterError(f"{key!r}: there are {len(mach)} machines")
    picks = [int(num) - 1] if num else range(len(mach))
    S_base = model.case.base.S_base
    out = []
    for j in picks:
        k = mach[j]
        i = model.param_names.index(f"gfm{k + 1}.{'J' if attr == 'H' else 'D'}")
        rating = model.case.gfm[k].mbase / S_base
        out.append(DesignParam(f"sg{j + 1}.{attr}", i, (2.0 if attr == "H" else 1.0) * rating))
    return out


def _gfm_place(name: str) -> int | None:
    m = re.match(r"^gfm(\d+)\.", name)
    return int(m.group(1)) - 1 if m else None


def values(dps: list[DesignParam], p) -> np.ndarray:
    """The designer's values of ``dps`` at the model parameters ``p``."""
    return np.array([d.value(p) for d in dps])
