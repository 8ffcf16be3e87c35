"""Simulation: IDAS runs of the reduced ODE and the network DAE, scenarios."""
