"""`python -m visreach`: the command line."""

from .cli.main import main

main()
