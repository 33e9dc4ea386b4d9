"""``TD3Config`` / ``TD3``: GRU-TD3 as a native RLlib algorithm on the new API stack (``TD3Config`` and
``TD3`` in td3_config.py, the training loop in td3_training.py).

The names stay importable from here, where they were defined before: checkpoints pickle them by this
module's name (the config, the algorithm class, the env snapshot's policy mapping fn), and RLlib's restore
imports them from it.  Only this module imports the other two, so no circle (issue 23).
"""

from .td3_config import TD3, TD3Config, _map_agent_to_module, _rllib_defaults, uav_module_id  # noqa: F401
from .td3_training import TD3_STATE, TD3Training, _first_result  # noqa: F401
