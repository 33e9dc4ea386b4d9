"""GRU-TD3 on RLlib's new API stack: config, algorithm, structures and inference.

Public API::

    from rllib_depoint.policies import TD3Config, TD3, load_policy_config, make_algorithm_config
    cfg = make_algorithm_config("env/parabolic_1d.yaml", "policies/centralized.yaml", seed=0)
    algo = cfg.build_algo(); algo.train()
    policy = load_inference_policy(checkpoint_dir); actions = policy.act(obs_blocks)  # (E,H,F) -> (E,N,d)
"""

import importlib

from .config import PolicyConfig, load_policy_config

#: the names imported when first used (PEP 562): RLlib and torch are heavy optional dependencies of the package
#: (~10 s of CPU on the 2-core box), which a command that only reads a policy YAML (``depoint config``, a
#: ``train`` refused before Ray starts, ``baseline``) must not pay for
_LAZY = {"TD3": ".algorithm", "TD3Config": ".algorithm", "make_algorithm_config": ".factory",
         "InferencePolicy": ".inference", "load_inference_policy": ".inference"}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = [
    "InferencePolicy", "PolicyConfig", "TD3", "TD3Config", "load_inference_policy", "load_policy_config",
    "make_algorithm_config",
]
