"""Runnable scripts on top of the library: ``python -m agents.train``, ``agents.evaluate``, ``agents.export``,
``agents.sweep`` and ``agents.replay`` (the README's "Package layout" table says what each folder holds)."""

from agents import _moved

_moved.install()  # the paths of the modules before the subpackages (agents/_moved.py), kept working
