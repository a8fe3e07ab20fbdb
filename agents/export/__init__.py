"""``python -m agents.export``: export a trained policy as a C99 header or as ONNX, and fly the exported C policy.

===============  ====================================================================================
module           what it holds
===============  ====================================================================================
``cli``          the command and :func:`export` (its docstring says what the files hold)
``policy``       the run's policy as plain float32 arrays, and the observations an export is checked on
``command``      the command of the actuator's table: its float64 reference and tolerance
``c_export``     the C header and :class:`CPolicyController`
``onnx_export``  the ONNX file and :class:`OnnxPolicyController`
``errors``       :class:`ExportError`
===============  ====================================================================================

The names of ``agents.export`` before it was a package are found here on first use.
"""

from agents._moved import lazy_names

#: Each public name -> the module it lives in.
_HOMES = {
    "ACTIVATIONS": "agents.export.policy",
    "COMMANDS": "agents.export.command",
    "CPolicyController": "agents.export.c_export",
    "C_FLAGS": "agents.export.c_export",
    "Command": "agents.export.command",
    "ExportError": "agents.export.errors",
    "ExportedPolicy": "agents.export.policy",
    "FILE_NAMES": "agents.export.cli",
    "FORMATS": "agents.export.cli",
    "ONNX_OPSET": "agents.export.onnx_export",
    "OnnxPolicyController": "agents.export.onnx_export",
    "c_compiler": "agents.export.c_export",
    "c_header": "agents.export.c_export",
    "check_export": "agents.export.cli",
    "check_onnx_installed": "agents.export.onnx_export",
    "check_output_dir": "agents.export.policy",
    "check_run_folder": "agents.export.policy",
    "command_of_action": "agents.export.command",
    "command_table_of": "agents.export.command",
    "command_tolerance": "agents.export.command",
    "export": "agents.export.cli",
    "load_policy": "agents.export.policy",
    "main": "agents.export.cli",
    "onnx_module": "agents.export.onnx_export",
    "record_observations": "agents.export.policy",
    "reference_actions": "agents.export.policy",
    "write_onnx": "agents.export.onnx_export",
}
__all__ = sorted(_HOMES)
__getattr__ = lazy_names(__name__, _HOMES)
