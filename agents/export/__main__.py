"""``python -m agents.export``: the command (:func:`agents.export.cli.main`)."""

from agents.export.cli import main

main()
