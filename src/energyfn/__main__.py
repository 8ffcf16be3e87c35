"""``python -m energyfn``: the command line."""

from .cli import main

main()
