"""Runnable scripts on top of the library: ``python -m agents.train``, ``agents.evaluate``, ``agents.replay``."""
