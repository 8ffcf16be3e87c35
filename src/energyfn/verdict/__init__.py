"""The verdict of one fault: fault-on trajectory, first exit, exit point, confirmation by simulation, CCT."""
