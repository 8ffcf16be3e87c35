"""Grid data: faults and contingencies, the case and its parameters, the readers."""
