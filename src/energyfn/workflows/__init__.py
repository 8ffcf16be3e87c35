"""Workflows over many faults: validation, screening, checks."""
