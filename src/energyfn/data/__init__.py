"""Grid data: the case and its parameters, faults and contingencies, and the readers (io/)."""
