"""Design: sensitivities and optimisation of the gains."""
