"""``python -m energyfn``: the command line."""

from .cli.app import main

main()
