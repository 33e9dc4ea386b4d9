"""The policy YAML's fields -> ``TD3Config`` fields, shared by the config builder (``factory``) and by
``TD3Config.validate`` (sweeps' dotted overrides). Its own module so that ``algorithm`` and ``factory``
both import it and neither imports the other back (CONTRIBUTING.md: no import circles)."""

from __future__ import annotations

from typing import Any

from ..env import MULTI_AGENT_ENV, TEAM_ENV, TEAM_VECTORIZE_MODE, load_scenario, register_envs
from .config import PolicyConfig, load_policy_config, td3_training_fields


def policy_training_fields(pol: PolicyConfig, scen) -> dict[str, Any]:
    """The ``TD3Config.training()`` fields that come from the policy YAML (and the scenario's reward start)."""
    # the same field mapping that gives TD3Config() its defaults (policies/config.py)
    return dict(structure=pol.structure, **td3_training_fields(pol.td3, pol.estimator),
                metrics_start_step=scen.reward.start_step)


# --- sweeps (rllib_depoint/tune): dotted YAML fields carried by the TD3Config itself ----------------------
def configure_env(cfg, pol: PolicyConfig, scen, seed, num_envs_per_env_runner: int | None = None) -> None:
    """The env of policy ``pol`` on scenario ``scen`` (a config) in ``cfg``: the centralized structure's team env,
    each EnvRunner's ``num_envs_per_env_runner`` envs (None: the policy's) as one batched vector env
    (``env/vector.py``); the CTDE structures' multi-agent env (RLlib's multi-agent runner loops over copies).
    The scenario travels as a dict, so remote EnvRunners need no access to its YAML file."""
    multi = pol.structure != "centralized"
    cfg.environment(MULTI_AGENT_ENV if multi else TEAM_ENV, env_config={"scenario": scen.model_dump(), "seed": seed})
    n = pol.env_runners.num_envs_per_env_runner if num_envs_per_env_runner is None else num_envs_per_env_runner
    cfg.env_runners(num_envs_per_env_runner=n, gym_env_vectorize_mode="sync" if multi else TEAM_VECTORIZE_MODE)


def apply_depoint_overrides(cfg) -> None:
    """Resolve ``cfg.depoint_overrides`` into ``cfg`` (a ``TD3Config``), in place (called by
    ``TD3Config.validate``; the type is not imported here, which would close a circle with ``algorithm``).

    ``depoint_overrides`` = ``{"scenario_base": <scenario dict or YAML path>, "policy_base": <policy dict or
    YAML path>, "n_uavs": <int or None>, "scenario": {dotted --env-set fields}, "policy": {dotted --set
    fields}}`` (other keys, e.g. a sweep's raw samples, are ignored).  The scenario and policy are loaded
    through ``load_scenario`` / ``load_policy_config``, so pydantic validates every value (a Tune sample
    included), and the env config and the policy's training fields are set from them.  Idempotent: it
    always starts from the bases, so validating a copy of the config again gives the same result.
    """
    ov = cfg.depoint_overrides
    scen = load_scenario(ov["scenario_base"], n_uavs=ov.get("n_uavs"), **dict(ov.get("scenario") or {}))
    pol = load_policy_config(ov["policy_base"], **dict(ov.get("policy") or {}))
    register_envs()
    configure_env(cfg, pol, scen, (cfg.env_config or {}).get("seed", cfg.seed))
    cfg.training(**policy_training_fields(pol, scen))
