"""Batch assessment: :func:`assess_many`, every t_c of every fault from one dense fault-on
trajectory per fault (V_cr once per post-fault network: ``critical_energy`` is memoised on
the model), simulations only where asked. Returns a :class:`~.table.ResultTable`."""

from __future__ import annotations

from typing import Iterable

import numpy as np

from ..errors import ParameterError
from ..model.model import Model
from .table import ResultTable


ASSESS_COLUMNS = ("fault", "t_clear", "criterion", "energy_function", "V_cr", "V_cr_source",
                  "V_tc", "V_max", "mu", "t_exit", "exit_reason", "energy_verdict", "predicted", "basis",
                  "simulated")


def assess_many(model: Model, faults: Iterable, tc_values: Iterable[float], *,
                criterion: str | None = None, confirm_mode: str = "auto",
                simulate: bool = False, t_end: float = 30.0,
                energy: str | None = None) -> ResultTable:
    """``assess`` for every fault x t_c, sharing one fault-on trajectory per fault
    (``energy``: the energy function, docs/method.md C18; None: the default)."""
    from ..verdict.assess import assess
    from ..analysis.energy import energy_function
    from ..simulation.scenario import resolve_fault, scenario
    from ..simulation.simulate import Simulator
    from ..conventions import DEFAULT_CRITERION
    from ..verdict.analysis import analyse_fault

    tcs = [float(t) for t in tc_values]
    if not tcs or not all(np.isfinite(t) and t >= 0 for t in tcs):
        raise ParameterError(f"t_c values must be finite and >= 0, got "
                             f"{', '.join(f'{t:g}' for t in tcs) or 'none'}")
    sim = Simulator(model)
    rows = []
    for f in faults:
        fault = resolve_fault(model, f)
        name = f if isinstance(f, str) else fault.name
        sc = scenario(model, fault)
        E = energy_function(model, sc.sep_post, kind=energy)
        fa = analyse_fault(sim, sc, E, criterion or DEFAULT_CRITERION,
                           t_max=max(2.0, 1.5 * max(tcs)))
        for tc in tcs:
            a = assess(model, fault, tc, simulate, confirm_mode=confirm_mode, t_end=t_end,
                       simulator=sim, analysis=fa)
            d = a.to_dict()
            rows.append({"fault": name, "t_clear": tc, "criterion": a.criterion,
                         "energy_function": a.energy_function,
                         "V_cr": a.V_cr, "V_cr_source": a.source, "V_tc": a.V_tc,
                         "V_max": a.V_max, "mu": a.mu, "t_exit": a.t_exit,
                         "exit_reason": a.exit_reason, "energy_verdict": a.energy_verdict,
                         "predicted": d["predicted"], "basis": a.basis,
                         "simulated": a.simulated})
    return ResultTable(tuple(rows), ASSESS_COLUMNS)
