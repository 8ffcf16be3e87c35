"""Validation of the energy verdict against time-domain simulation over faults x t_c."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .cct import resolve_fault
from .critical import critical_energy
from .energy import energy_function, stability_index
from .model import Model
from .simulate import STABLE_OUTCOMES, Outcome, Simulator, scenario

CRITERIA = ("uep", "min")
COUNT_KEYS = ("true_stable", "false_stable", "conservative", "true_unstable", "uncertified")


@dataclass(frozen=True)
class ValidationRow:
    fault: str
    t_clear: float
    V_tc: float
    mu: dict                    # criterion -> mu (None if uncertified)
    outcome: Outcome

    @property
    def stable(self) -> bool:
        return self.outcome in STABLE_OUTCOMES


@dataclass(frozen=True)
class Validation:
    rows: list[ValidationRow]
    V_cr: dict                  # fault -> {criterion: value}
    counts: dict = field(default_factory=dict)   # fault -> criterion -> key -> int

    def to_dict(self) -> dict:
        return {"V_cr": self.V_cr, "counts": self.counts,
                "false_stable": {f: {c: self.counts[f][c]["false_stable"] for c in CRITERIA}
                                 for f in self.counts},
                "rows": [{"fault": r.fault, "t_clear": r.t_clear, "V_tc": r.V_tc,
                          "mu": r.mu, "simulated": r.outcome.value} for r in self.rows]}


def _category(mu, stable) -> str:
    if mu is None:
        return "uncertified"
    if mu > 0:
        return "true_stable" if stable else "false_stable"
    return "conservative" if stable else "true_unstable"


def validate(model: Model, faults, tc_values, *, t_end: float = 30.0,
             on_step: Callable[[str, float], None] | None = None) -> Validation:
    """For each fault and t_c: mu by both criteria beside the simulated outcome, with counts."""
    sim = Simulator(model)
    rows, vcr, counts = [], {}, {}
    for f in faults:
        fault = resolve_fault(model, f)
        name = f if isinstance(f, str) else getattr(fault, "name", str(fault))
        sc = scenario(model, fault)
        E = energy_function(model, sc.sep_post)
        ce = critical_energy(model, sc.sep_post, "uep", energy=E)
        cands = [v for v in (ce.V_uep, ce.V_boundary) if v is not None]
        vals = {"uep": ce.value,                         # eq. (39) literally takes the lower:
                "min": min(cands) if cands and ce.value is not None else None}
        vcr[name] = vals
        counts[name] = {c: {k: 0 for k in COUNT_KEYS} for c in CRITERIA}
        for tc in tc_values:
            tr = sim.run(sc, float(tc), t_end, with_energy=False)
            V_tc = E.V(tr.x_clear)
            mus = {c: (stability_index(V_tc, vals[c]) if vals[c] else None) for c in CRITERIA}
            row = ValidationRow(name, float(tc), V_tc, mus, tr.outcome)
            rows.append(row)
            for c in CRITERIA:
                counts[name][c][_category(mus[c], row.stable)] += 1
            if on_step:
                on_step(name, float(tc))
    return Validation(rows, vcr, counts)


def parse_range(text: str) -> np.ndarray:
    """'a:b:step' (inclusive of b within rounding) or a comma list."""
    from .errors import ParameterError

    try:
        if ":" in text:
            a, b, s = (float(v) for v in text.split(":"))
            if s <= 0 or b < a:
                raise ValueError
            return np.round(np.arange(a, b + s / 2, s), 10)
        return np.array([float(v) for v in text.split(",") if v.strip()])
    except ValueError:
        raise ParameterError(f"--tc-range expects a:b:step with step > 0 and b >= a, or a "
                             f"comma list; got {text!r}") from None
