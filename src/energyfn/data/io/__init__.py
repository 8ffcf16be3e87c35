"""Readers: MATPOWER (matpower), PSS/E (psse) and the TOML case files (toml)."""
