"""The network: Y-bus and Kron reduction, the power flow, machines from the power flow."""
