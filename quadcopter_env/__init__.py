"""quadcopter_env: ``Quadcopter-v0``, a Gymnasium environment on an exact analytic quadcopter model.

``import quadcopter_env`` registers the ids, so ``gym.make("Quadcopter-v0")`` works; so does
``gym.make("quadcopter_env:Quadcopter-v0")`` without a prior import.
"""

from quadcopter_env import _moved
from quadcopter_env._first_use import install_compile_notice
from quadcopter_env._kernel_cache import drop_stale_kernels

_moved.install()  # the import paths of before the subpackages keep working

drop_stale_kernels()  # before any kernel is loaded from Numba's cache
install_compile_notice()  # a line on stderr when kernels compile, so the wait is not taken for a hang

from quadcopter_env.envs.env import QuadcopterEnv  # noqa: E402
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv  # noqa: E402
from quadcopter_env.physics.params import PRESETS, QuadParams, load_params  # noqa: E402
from quadcopter_env.registration import ENV_IDS, register_envs  # noqa: E402
from quadcopter_env.tasks.hover import REWARD_TERMS, HoverTask, RewardWeights  # noqa: E402

__version__ = "0.1.0"
__all__ = [
    "ENV_IDS",
    "PRESETS",
    "REWARD_TERMS",
    "HoverTask",
    "QuadParams",
    "QuadcopterEnv",
    "QuadcopterVectorEnv",
    "RewardWeights",
    "__version__",
    "load_params",
]

register_envs()
