"""Equilibria, energy functions, critical energies and the local certificate of a model."""
