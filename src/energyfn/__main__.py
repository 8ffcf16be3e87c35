"""``python -m energyfn``: the command line."""

from .cli import app

app(prog_name="energyfn")
