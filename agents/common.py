"""Deprecated: ``agents.common`` is split by concern into :mod:`agents.config` (the training config),
:mod:`agents.files` (atomic writes, JSON documents), :mod:`agents.hover_policy` (the policy class and its
arguments) and :mod:`agents.schedule` (the learning-rate schedule). Its names are still found here, with a
``DeprecationWarning`` naming their new path (models saved before refer to ``agents.common.HoverPolicy``)."""

from agents._moved import moved_names

#: Each name this module held -> the module it lives in now.
_HOMES = {
    "ACTIVATIONS": "agents.config",
    "CONFIG_RANGES": "agents.config",
    "CONFIG_TYPES": "agents.config",
    "CONFIG_DIR": "agents.config",
    "DEFAULT_CONFIG": "agents.config",
    "HoverPolicy": "agents.hover_policy",
    "LearningRateSchedule": "agents.schedule",
    "NORMALIZE_KWARGS": "agents.config",
    "POLICIES": "agents.config",
    "POLICY_KWARGS": "agents.config",
    "apply_overrides": "agents.config",
    "atomic_write": "agents.files",
    "atomic_write_text": "agents.files",
    "check_parent_folder": "agents.files",
    "heading_frame_arguments": "agents.hover_policy",
    "hover_policy_class": "agents.hover_policy",
    "load_config": "agents.config",
    "parse_env_overrides": "agents.config",
    "policy_arguments": "agents.hover_policy",
    "read_json_document": "agents.files",
    "set_dotted_key": "agents.config",
    "validate_config": "agents.config",
}
__getattr__ = moved_names(__name__, _HOMES)
