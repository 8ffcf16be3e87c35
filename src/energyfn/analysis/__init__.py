"""Equilibria, energy functions and critical energies of a model."""
