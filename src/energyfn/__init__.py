"""energyfn: transient stability of mixed GFL/GFM inverter grids by a local energy function.

Public API (everything else is internal)::

    case  = energyfn.load_case("ieee14_mixed").variant("case1")
    model = energyfn.build_model(case)
    sep   = energyfn.find_sep(model)

Subpackages, the pipeline from the bottom up (each imports only from those below it,
deferred imports too; tests/test_structure.py checks it)::

    errors, conventions, outputs, threads, version   the ground: errors, defaults, files
    data        faults, contingency names, the case and its parameters, MATPOWER / PSS/E
    network     Y-bus and Kron reduction, power flow, machines from the power flow
    model       the CasADi system, current limiters, the NumPy reference
    analysis    equilibria, energy functions, critical energies, the local certificate
    simulation  IDAS runs of the reduced ODE and the network DAE, scenarios
    verdict     fault-on trajectory, first exit, exit point, confirmation, CCT
    design      sensitivities, optimisation          workflows  validate, screen, checks
    present     console reports, figures, the paper study
    cli         the command line
"""

from __future__ import annotations

from .data.case import Case
from .network.machines import load_case
from .analysis.equilibria import Equilibrium, find_sep
from .errors import (CaseError, ConvergenceError, EnergyfnError, NetworkError, NumericalError,
                     ParameterError, UnstableEquilibriumError)
from .data.faults import BusFault, LineOutage, SlackVoltageSag
from .model.model import Model, build_model
from .analysis.energy import EnergyFunction, energy_function, stability_index
from .analysis.critical import CriticalEnergy, closest_uep, critical_energy, find_equilibria
from .simulation.options import Outcome, SimOptions
from .simulation.simulate import Simulator, simulate
from .simulation.trajectory import Trajectory
from .conventions import CRITERIA, DEFAULT_CRITERION
from .verdict.analysis import (FaultAnalysis, LocalCertificate, analyse_fault, confirm,
                              local_certificate)
from .verdict.cct import CCTResult, critical_clearing_time
from .verdict.assess import Assessment, assess
from .workflows.validate import Validation, validate
from .workflows.batch import assess_many
from .workflows.screen import Contingency, ScreenResult, contingency_list, screen
from .workflows.table import ResultTable
from .design.sensitivity import Sensitivity, sensitivity
from .design.optimize import OptimizeResult, optimize

from .version import __version__  # noqa: E402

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
