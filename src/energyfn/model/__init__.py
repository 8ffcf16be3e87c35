"""The CasADi model: state and parameter layout, the system, current limiters."""
