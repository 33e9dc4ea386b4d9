"""GRU-TD3 on RLlib's new API stack: config, algorithm, structures and inference.

Public API::

    from rllib_depoint.policies import TD3Config, TD3, load_policy_config, make_algorithm_config
    cfg = make_algorithm_config("env/parabolic_1d.yaml", "policies/centralized.yaml", seed=0)
    algo = cfg.build_algo(); algo.train()
    policy = load_inference_policy(checkpoint_dir); actions = policy.act(obs_blocks)  # (E,H,F) -> (E,N,d)
"""

from .algorithm import TD3, TD3Config
from .config import PolicyConfig, load_policy_config
from .factory import make_algorithm_config
from .inference import InferencePolicy, load_inference_policy

__all__ = [
    "InferencePolicy", "PolicyConfig", "TD3", "TD3Config", "load_inference_policy", "load_policy_config",
    "make_algorithm_config",
]
