"""policies/*.yaml -> typed PolicyConfig -> TD3Config: validation, overrides and the module layout of
each structure (no Ray needed: specs are only built, not run)."""

import pytest

from rllib_depoint.errors import ConfigError
from rllib_depoint.experiments.reproduce_rows import NETS
from rllib_depoint.policies import PolicyConfig, load_policy_config, make_algorithm_config
from rllib_depoint.policies.rl_modules import TD3ActorRLModule, TD3TorchRLModule, TeamCriticRLModule

STRUCTURES = ["centralized", "ctde_joint", "ctde_local"]


@pytest.mark.parametrize("name", STRUCTURES)
def test_shipped_yaml_validates_with_fujimoto_defaults(name):
    cfg = load_policy_config(f"policies/{name}.yaml")
    assert cfg.structure == name
    t = cfg.td3
    assert (t.gamma, t.tau, t.actor_lr, t.critic_lr, t.batch_size) == (0.99, 0.005, 3e-4, 3e-4, 256)
    assert (t.policy_delay, t.target_noise, t.target_noise_clip, t.exploration_noise) == (2, 0.2, 0.5, 0.1)
    assert cfg.estimator.kind == "gru" and cfg.estimator.use_rate and cfg.estimator.train_every == "episode"
    # the code keeps Fujimoto's nets and ratio (sfujim/TD3's keyword defaults); the YAMLs ship this project's
    # faster setting, the one Table I trains (reproduce_rows.NETS), and differ from the code in nothing else
    assert load_policy_config(f"policies/{name}.yaml", **NETS) == cfg  # it already says NETS
    code = PolicyConfig(structure=name, name=name)
    assert (code.td3.hidden, code.estimator.hidden, code.td3.updates_per_env_step,
            code.env_runners.num_envs_per_env_runner) == ([256, 256], 64, 1.0, 1)
    differs = {f"{section}.{k}" for section in ("td3", "estimator", "env_runners")
               for k, v in getattr(cfg, section).model_dump().items() if getattr(code, section).model_dump()[k] != v}
    assert differs == set(NETS), differs


def test_bad_fields_name_the_field():
    with pytest.raises(ConfigError, match="structure"):
        load_policy_config({"structure": "decentralized"})
    with pytest.raises(ConfigError, match="td3.tau"):
        load_policy_config({"td3": {"tau": 0}})
    with pytest.raises(ConfigError, match="lerning_rate"):  # unknown keys are errors, not ignored
        load_policy_config({"td3": {"lerning_rate": 1e-3}})
    with pytest.raises(ConfigError, match="does not exist"):
        load_policy_config("policies/nope.yaml")


def test_dotted_overrides_and_no_gru_ablation():
    cfg = load_policy_config("policies/centralized.yaml", **{"td3.warmup_steps": 100, "estimator.kind": "none"})
    assert cfg.td3.warmup_steps == 100 and cfg.estimator.kind == "none"
    assert cfg.estimator.use_rate is False  # no GRU -> no estimate rate


def test_centralized_spec_is_one_module_with_critic_and_inference_view():
    cfg = make_algorithm_config("env/parabolic_1d.yaml", "policies/centralized.yaml", seed=0)
    spec = cfg.get_default_rl_module_spec()
    assert spec.module_class is TD3TorchRLModule
    assert spec.model_config["action_dim"] == 2 and spec.model_config["layout"]["width"] == 4
    assert cfg.env == "depoint_team" and cfg.actor_module_ids() == ["default_policy"]
    cfg.validate()


@pytest.mark.parametrize("structure, local", [("ctde_joint", False), ("ctde_local", True)])
def test_ctde_spec_has_per_uav_actors_and_one_learner_only_critic(structure, local):
    cfg = make_algorithm_config("env/parabolic_1d.yaml", f"policies/{structure}.yaml", seed=0, n_uavs=3)
    full = cfg.get_multi_rl_module_spec()
    assert set(full.rl_module_specs) == {"uav_0", "uav_1", "uav_2", "shared_critic"}
    critic = full.rl_module_specs["shared_critic"]
    assert critic.module_class is TeamCriticRLModule and critic.learner_only
    assert critic.model_config["action_dim"] == 3  # the joint action of all UAVs
    actor = full.rl_module_specs["uav_1"]
    assert actor.module_class is TD3ActorRLModule and actor.model_config["action_dim"] == 1
    # S-hat = 3 relative positions + 1 rate; a local actor sees its own position and the rate
    assert actor.model_config["input_index"] == ([1, 3] if local else None)
    env_runner_view = cfg.get_multi_rl_module_spec(inference_only=True)
    assert set(env_runner_view.rl_module_specs) == {"uav_0", "uav_1", "uav_2"}
    assert cfg.policy_mapping_fn("uav_2", None) == "uav_2"
    assert cfg.env == "depoint_multi"
