"""``python -m agents.sweep``: the command (:func:`agents.sweep.cli.main`)."""

from agents.sweep.cli import main

main()
