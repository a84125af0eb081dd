"""Training: PPO shared by all vehicles, on stable-baselines3 or RLlib.

* :mod:`.config`: the config keys every backend has; :mod:`.launch`: the backend by config;
* :mod:`.modes`: the training modes (none, filter, residual) as env wrappers;
* :mod:`.run`: start and end of a run, training-time evaluation;
* :mod:`.sb3_vec_env` + :mod:`.sb3`: the SB3 VecEnv adapter and trainer;
* :mod:`.rllib`: the RLlib trainer (the ``distributed`` extra).
"""
