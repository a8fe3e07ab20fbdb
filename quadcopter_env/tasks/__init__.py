"""The tasks, one module each with the compiled task interface (docs/extending.md): :mod:`.hover` (the default,
``task="hover"``) and :mod:`.track` (``task="track"``)."""

from quadcopter_env._moved import forward_names

# Until the move into subpackages this path was the hover task's module; its names are still found here.
__getattr__ = forward_names(__name__, "quadcopter_env.tasks", "quadcopter_env.tasks.hover")
