"""GRU-TD3 through RLlib: Algorithm.train() with local and remote EnvRunners, the TD3 update counts,
weight sync to EnvRunners, checkpoint round trip with exact resume, inference from a checkpoint."""

import numpy as np
import pytest
import torch

from rllib_depoint.policies import TD3, load_inference_policy, make_algorithm_config

SCENARIO = "env/parabolic_1d.yaml"
# one update per env step (and one env per EnvRunner) pinned: the counts below are asserted (the shipped
# defaults may change)
SMALL = {"td3.hidden": [32, 32], "td3.batch_size": 64, "td3.warmup_steps": 300, "estimator.hidden": 16,
         "td3.updates_per_env_step": 1.0}


def small_config(structure="centralized", **kw):
    return make_algorithm_config(SCENARIO, f"policies/{structure}.yaml", seed=3, env_steps_per_iteration=300,
                                 num_envs_per_env_runner=1, **{**SMALL, **kw})


def _learner(algo):
    return algo.learner_group._learner


def _critic_results(res, cfg):
    return res["learners"][cfg.critic_module_id()]


def test_centralized_train_local_env_runner(ray_session):
    cfg = small_config()
    algo = cfg.build_algo()
    try:
        r1 = algo.train()  # warm-up only: random actions, no updates yet
        assert cfg.critic_module_id() not in r1.get("learners", {})
        r2 = algo.train()
        lr = _learner(algo)
        # one update per env step after warm-up, policy delay 2 -> half as many actor updates
        assert lr._num_critic_updates == 300 and lr._num_actor_updates == 150
        crit = _critic_results(r2, cfg)
        assert np.isfinite(crit["critic_loss"]) and np.isfinite(crit["actor_loss"])
        er = r2["env_runners"]
        for key in ("depointing_rmse_deg", "collisions"):
            assert key in er or r2["env_runners"].get("num_episodes", 0) == 0
        # targets are polyak copies: moved away from the init but not equal to the main nets
        mod = lr.module[cfg.critic_module_id()]
        w, tw = mod.actor.nets[0][0].weight, mod._target_actor.nets[0][0].weight
        assert not torch.equal(w, tw)
        # the EnvRunner acts with the learner's current actor and GRU (synced by module ID)
        runner_state = algo.env_runner.module.get_state()
        for k, v in mod.get_state(inference_only=True).items():
            assert np.allclose(runner_state[k], v), k
        assert not any(k.startswith(("critic", "_target")) for k in runner_state)  # inference-only view
        r3 = algo.train()
        r4 = algo.train()  # > 1000 rows since the pretraining: one per-episode GRU training
        assert "gru_rmse_deg" in r4["env_runners"] and np.isfinite(r4["env_runners"]["gru_rmse_deg"])
        assert r4["env_runners"]["num_episodes_lifetime"] >= 1
        assert np.isfinite(r4["env_runners"]["depointing_rmse_deg"])
        assert lr._num_estimator_updates > 0
        del r3
    finally:
        algo.stop()


def test_ctde_shared_critic_with_remote_env_runner(ray_session):
    cfg = make_algorithm_config(SCENARIO, "policies/ctde_joint.yaml", seed=4, env_steps_per_iteration=300,
                                num_env_runners=1, num_envs_per_env_runner=1, **SMALL)
    algo = cfg.build_algo()
    try:
        assert algo.env_runner_group.num_remote_env_runners() == 1
        algo.train()
        res = algo.train()
        lr = _learner(algo)
        # one shared critic module for the team; per-UAV actors
        assert set(lr.module.keys()) == {"uav_0", "uav_1", "shared_critic"}
        assert lr._num_critic_updates >= 300
        assert np.isfinite(res["learners"]["shared_critic"]["critic_loss"])
        # the remote EnvRunner holds only the actors (the critic is learner_only) with current weights
        remote = algo.env_runner_group.foreach_env_runner(
            lambda w: {mid: w.module[mid].get_state() for mid in w.module.keys()}, local_env_runner=False)[0]
        assert set(remote) == {"uav_0", "uav_1"}
        for mid in ("uav_0", "uav_1"):
            for k, v in lr.module[mid].get_state(inference_only=True).items():
                assert np.allclose(remote[mid][k], v), (mid, k)
    finally:
        algo.stop()


def test_two_data_parallel_learners_stay_identical_and_equal_one_learner_on_the_whole_minibatch(ray_session):
    """num_learners=2 (RLlib's remote learners, a torch process group): each learner steps on its shard of
    every minibatch with the gradients averaged over both, so the two stay identical and their update is one
    learner's on the whole minibatch (target-smoothing noise off: it is each learner's own draw)."""
    from ray.rllib.policy.sample_batch import MultiAgentBatch, SampleBatch

    def params(learner):
        from rllib_depoint.policies.learner import _unwrapped

        return {f"{mid}/{n}": p.detach().numpy().copy() for mid in sorted(learner.module.keys())
                for n, p in _unwrapped(learner.module[mid]).named_parameters()}

    both = small_config("ctde_joint", **{"td3.target_noise": 0.0}).learners(num_learners=2)
    one = small_config("ctde_joint", **{"td3.target_noise": 0.0, "td3.batch_size": 128})
    algo2, algo1 = both.build_algo(), one.build_algo()
    try:
        algo2.train()  # warm-up rows, the normalizer and the GRU's pre-training (averaged steps already)
        group = algo2.learner_group
        assert not group.is_local and len(group) == 2
        before = [r.get() for r in group.foreach_learner(params)]
        assert all(np.array_equal(before[0][k], before[1][k]) for k in before[0])
        algo1.learner_group.set_state(group.get_state())  # the same weights, optimizer states and counters
        k, bs, cid = 4, 64, both.critic_module_id()
        rows = algo2._buffer.sample(2 * k * bs)
        group.update(batch=MultiAgentBatch({cid: SampleBatch(rows)}, env_steps=2 * k * bs))
        # learner l's i-th minibatch is rows[l k bs + i bs :][: bs]; the single learner gets both at once
        order = np.concatenate([np.r_[i * bs:(i + 1) * bs, (k + i) * bs:(k + i + 1) * bs] for i in range(k)])
        algo1.learner_group.update(batch=MultiAgentBatch({cid: SampleBatch({n: v[order] for n, v in rows.items()})},
                                                         env_steps=2 * k * bs))
        after = [r.get() for r in group.foreach_learner(params)]
        local = params(algo1.learner_group._learner)
        assert all(np.array_equal(after[0][n], after[1][n]) for n in after[0])  # still identical
        moved = [n for n in after[0] if not np.array_equal(after[0][n], before[0][n])]
        assert any(n.startswith("shared_critic/critic") for n in moved) and any(n.startswith("uav_") for n in moved)
        for n in after[0]:
            np.testing.assert_allclose(after[0][n], local[n], rtol=1e-4, atol=1e-6, err_msg=n)
        # and the live algorithm exports / acts from its remote learners' weights
        from rllib_depoint.policies import load_inference_policy

        probe = np.random.default_rng(0).normal(size=(4, 5, 4)).astype(np.float32)
        remote, near = load_inference_policy(algo2), load_inference_policy(algo1)
        remote.reset(4)
        near.reset(4)
        np.testing.assert_allclose(remote.act(probe), near.act(probe), rtol=1e-4, atol=1e-6)
    finally:
        algo2.stop()
        algo1.stop()


def _fingerprint(res, cfg):
    crit = _critic_results(res, cfg)
    er = res["env_runners"]
    values = [crit[k] for k in ("critic_loss", "actor_loss", "q_mean")] + [
        er.get(k, np.nan) for k in ("episode_return_mean", "depointing_rmse_deg", "gru_rmse_deg")
    ] + [res["td3/replay_buffer_size"], res["td3/env_steps_lifetime"]]
    return [None if not np.isfinite(float(v)) else round(float(v), 10) for v in values]


@pytest.mark.parametrize("structure", ["centralized", "ctde_local"])
def test_checkpoint_round_trip_resumes_exactly(ray_session, tmp_path, structure):
    cfg = small_config(structure)
    algo = cfg.build_algo()
    try:
        for _ in range(3):
            algo.train()
        algo.save_to_path(str(tmp_path / "ckpt"))
        expected = [_fingerprint(algo.train(), cfg) for _ in range(2)]  # crosses a GRU training too
        probe = np.random.default_rng(0).normal(size=(4, 5, 4)).astype(np.float32)
        expected_act = load_inference_policy(algo).act(probe)
    finally:
        algo.stop()
    restored = TD3.from_checkpoint(str(tmp_path / "ckpt"))
    try:
        assert len(restored._buffer) == 900
        got = [_fingerprint(restored.train(), cfg) for _ in range(2)]
        assert got == expected
        policy = load_inference_policy(restored)
        assert np.allclose(policy.act(probe), expected_act, atol=1e-6)
        # acting on the block just measured reuses that GRU pass and decides exactly the same
        policy.estimate_deg(probe)
        assert np.array_equal(policy.act(probe), policy.act(probe.copy()))
        other = probe + 0.5
        policy.estimate_deg(other)
        assert np.array_equal(policy.act(probe), policy.act(probe.copy()))  # a stale pass is not reused
    finally:
        restored.stop()
    # a checkpoint also serves decisions without building the algorithm
    policy = load_inference_policy(str(tmp_path / "ckpt"))
    acts = policy.act(probe)
    assert acts.shape == (4, 2, 1) and np.all(np.abs(acts) <= 1)
    policy.reset(4)
    assert np.array_equal(policy.act(probe), acts)  # deterministic, stateless
