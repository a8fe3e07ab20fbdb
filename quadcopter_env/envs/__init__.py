"""The Gymnasium and Stable-Baselines3 faces: :mod:`.env` (``gym.make``), :mod:`.vector_env` (``gym.make_vec``),
:mod:`.sb3` (an SB3 ``VecEnv``)."""
