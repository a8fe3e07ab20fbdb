"""The project's parameter API, from wherever the package keeps it (``physics.params`` after the move into
subpackages, ``params`` before), so this subpackage imports it without a deprecation warning either way."""

try:
    from quadcopter_env.physics.params import PRESETS, QuadParams, load_params, params_from_mapping
except ImportError:  # the layout before the move
    from quadcopter_env.params import PRESETS, QuadParams, load_params, params_from_mapping

__all__ = ["PRESETS", "QuadParams", "load_params", "params_from_mapping"]
