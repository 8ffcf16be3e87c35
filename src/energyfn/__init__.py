"""energyfn: transient stability of mixed GFL/GFM inverter grids by a local energy function.

Public API (everything else is internal)::

    case  = energyfn.load_case("ieee14_mixed").variant("case1")
    model = energyfn.build_model(case)
    sep   = energyfn.find_sep(model)

Layers (each module imports only from layers above it in this list, deferred imports too)::

    errors, conventions, faults
    case          parse + validate TOML / MATPOWER into frozen dataclasses
    network       Y-bus, faults, Kron reduction;   powerflow
    grid          machines, power-flow initialisation, load_case
    model         the CasADi system;  equilibria;  energy;  critical
    simulate      IDAS runs, scenarios
    faulton       fault-on trajectory, first exit (C10)
    exitpoint     exit point / controlling UEP (C14)
    certificate   proved ellipsoid, confirmation (C11)
    verdict       analyse_fault: one fault, every t_c
    cct;  assess, validate, screen, sensitivity;  optimize, study;  report, plot;  cli
"""

from __future__ import annotations

from .case import Case
from .grid import load_case
from .equilibria import Equilibrium, find_sep
from .errors import (CaseError, ConvergenceError, EnergyfnError, NetworkError, NumericalError,
                     ParameterError, UnstableEquilibriumError)
from .faults import BusFault, LineOutage, SlackVoltageSag
from .model import Model, build_model
from .energy import EnergyFunction, energy_function, stability_index
from .critical import CriticalEnergy, closest_uep, critical_energy, find_equilibria
from .simulate import Outcome, Simulator, SimOptions, Trajectory, simulate
from .verdict import (CRITERIA, DEFAULT_CRITERION, FaultAnalysis, LocalCertificate,
                      analyse_fault, confirm, local_certificate)
from .cct import CCTResult, critical_clearing_time
from .assess import Assessment, assess
from .validate import Validation, validate
from .screen import Contingency, ResultTable, ScreenResult, assess_many, contingency_list, screen
from .sensitivity import Sensitivity, sensitivity
from .optimize import OptimizeResult, optimize

__version__ = "0.1.0"

__all__ = [
    "Case", "load_case", "Model", "build_model", "Equilibrium", "find_sep",
    "EnergyFunction", "energy_function", "stability_index", "CriticalEnergy",
    "critical_energy", "find_equilibria", "closest_uep",
    "Outcome", "Simulator", "SimOptions", "Trajectory", "simulate", "CCTResult",
    "CRITERIA", "DEFAULT_CRITERION", "FaultAnalysis", "analyse_fault", "LocalCertificate",
    "local_certificate", "confirm", "Validation", "validate", "assess_many", "screen",
    "contingency_list", "Contingency", "ResultTable", "ScreenResult",
    "critical_clearing_time", "Assessment", "assess", "Sensitivity", "sensitivity",
    "OptimizeResult", "optimize",
    "SlackVoltageSag", "BusFault", "LineOutage",
    "EnergyfnError", "CaseError", "NetworkError", "ParameterError", "ConvergenceError",
    "UnstableEquilibriumError", "NumericalError",
]
