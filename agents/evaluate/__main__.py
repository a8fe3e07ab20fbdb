"""``python -m agents.evaluate``: the command (:func:`agents.evaluate.cli.main`)."""

from agents.evaluate.cli import main

main()
