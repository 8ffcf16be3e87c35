"""A fault turned into the segments a simulation integrates: the fault-on and post-fault
parameters and network vectors, and the pre- and post-fault equilibria (Scenario).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..analysis.equilibria import Equilibrium, find_sep, solve_equilibrium
from ..errors import ConvergenceError, ParameterError, in_words, one_of
from ..data.faults import BusFault, Fault, LineOutage, SlackVoltageSag
from ..model.limits import check_operating_point
from ..model.model import Model
from ..data.contingencies import fault_by_name
from ..network.reduction import post_fault_fault, reduce


@dataclass(frozen=True)
class Scenario:
    """Parameters and network vectors of the fault-on and post-fault segments."""

    fault: Fault
    p_fault: np.ndarray
    net_fault: np.ndarray
    p_post: np.ndarray
    net_post: np.ndarray
    sep_pre: Equilibrium
    sep_post: Equilibrium           # with post_sep != "stable": the angle reference only
    # "stable"; "absent" (no post-fault equilibrium found: sep_post is the pre-fault SEP) or
    # "unstable" (sep_post is the unstable post-fault equilibrium): scenario(post_fault="any")
    post_sep: str = "stable"


def resolve_fault(model: Model, fault: Fault | str) -> Fault:
    """A fault object, the name of one of the case's faults, or a contingency name as
    ``energyfn screen`` gives them (``bus7``, ``fault4_trip4-5``, ``bus7:z=0.01j``)."""
    if isinstance(fault, str):
        faults = model.case.faults
        if fault in faults:
            return faults[fault]
        named = fault_by_name(model.case, fault)
        if named is None:
            raise ParameterError(f"{model.case.file}: unknown fault {fault!r}; the case "
                                 f"defines {in_words(sorted(faults)) or 'none'}, and any busN, "
                                 f"faultN_tripA-B (optionally :z=0.01j) works")
        return named
    return fault


POST_FAULT = ("stable", "any")


def scenario(model: Model, fault: Fault | str, sep: Equilibrium | None = None, *,
             post_fault: str = "stable") -> Scenario:
    """The fault (an object or a case fault's name) turned into segment parameters; the
    post-fault SEP included. ``post_fault="stable"`` (every verdict) refuses a fault-and-
    trip whose post-fault equilibrium is absent or not small-signal stable; ``"any"`` (a
    plain simulation) returns it with ``post_sep`` saying which."""
    if post_fault not in POST_FAULT:
        raise ParameterError(f"post_fault must be one of {one_of(POST_FAULT)}, got "
                             f"{post_fault!r}")
    fault = resolve_fault(model, fault)
    if not isinstance(fault, (SlackVoltageSag, BusFault, LineOutage)):
        raise ParameterError(f"unknown fault object of type {type(fault).__name__}: use a "
                             f"SlackVoltageSag, BusFault or LineOutage, or a fault's name")
    sep = sep or find_sep(model)
    p = sep.p
    p_fault = p.copy()
    if isinstance(fault, SlackVoltageSag):
        if fault.U_fault < 0:
            raise ParameterError(f"slack voltage during the fault must be >= 0, got {fault.U_fault}")
        p_fault[model.param_index("slack.U")] = fault.U_fault
    net_fault = reduce(model.case, fault).vector()
    post = post_fault_fault(fault)
    net_post = sep.net if post is None else reduce(model.case, post).vector()
    sep_post, status = sep, "stable"
    if post is not None:
        sp = solve_equilibrium(model, sep.delta, sep.iref, p, net_post)
        status = "absent" if sp is None else "unstable" if sp.type > 0 else "stable"
        if status != "stable" and post_fault == "stable":
            raise ConvergenceError(post_sep_words(fault, status, sp) + (
                ": the post-fault network cannot carry the pre-fault operating point"
                if sp is None else "") + "; energyfn simulate runs it anyway")
        sep_post = sep if sp is None else sp
    check_operating_point(model, sep, "the pre-fault operating point")
    if sep_post is not sep and status == "stable":
        check_operating_point(model, sep_post,
                              f"the post-fault equilibrium after {in_words(fault)}")
    return Scenario(fault, p_fault, net_fault, p, net_post, sep, sep_post, status)


def post_sep_words(fault, status: str, sp) -> str:
    """What is wrong with the post-fault equilibrium of ``fault``, in words."""
    if status == "absent":
        return f"no post-fault equilibrium after {in_words(fault)}"
    re_max = float(np.max(sp.eigenvalues.real))
    return (f"the post-fault equilibrium after {in_words(fault)} is not small-signal stable "
            f"(largest eigenvalue real part {re_max:.3g} 1/s)")
