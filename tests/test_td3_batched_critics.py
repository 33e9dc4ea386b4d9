"""The batched twin critic (policies/critics.py) is the two separate critics it replaced, stacked: same
outputs and gradients (to 1e-6) with the same weights, same initial weights from the same seed, same Adam
trajectory; checkpoints of the separate critics (weights and Adam moments) load into it."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from rllib_depoint.policies import td3_math
from rllib_depoint.policies.critics import BatchedTwinQ, stack_critic_adam_state
from rllib_depoint.policies.nets import TwinQ, make_adam

HIDDEN = [[8], [32, 24], [64, 64, 16]]
TOL = dict(rtol=1e-6, atol=1e-6)


def _pair(hidden, seed=0, state_dim=5, action_dim=3):
    torch.manual_seed(seed)
    sep = TwinQ(state_dim, action_dim, hidden)
    torch.manual_seed(seed)
    bat = BatchedTwinQ(state_dim, action_dim, hidden)
    return sep, bat


def _batch(n=64, state_dim=5, action_dim=3, seed=1):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(n, state_dim, generator=g), torch.rand(n, action_dim, generator=g) * 2 - 1,
            torch.randn(n, generator=g))


def _stacked(sep: TwinQ, bat: BatchedTwinQ, attr: str = "data"):
    """Per stacked parameter of ``bat``: the pair of TwinQ tensors (``attr``: data or grad) it holds."""
    lin = [[m for m in head if isinstance(m, torch.nn.Linear)] for head in (sep.q1, sep.q2)]
    out = {}
    for i in range(bat.n_layers):
        out[f"weights.{i}"] = torch.stack([getattr(ls[i].weight, attr) for ls in lin])
        out[f"biases.{i}"] = torch.stack([getattr(ls[i].bias, attr) for ls in lin])
    return out


@pytest.mark.parametrize("hidden", HIDDEN)
def test_same_seed_gives_the_same_initial_critics(hidden):
    sep, bat = _pair(hidden)
    want = _stacked(sep, bat)
    for name, p in bat.named_parameters():
        assert torch.equal(p, want[name]), name


@pytest.mark.parametrize("hidden", HIDDEN)
def test_outputs_and_gradients_equal_two_separate_critics(hidden):
    sep, bat = _pair(hidden)
    s, a, y = _batch()
    q_sep, q_bat = sep(s, a), bat(s, a)
    for x, z in zip(q_sep, q_bat):
        assert z.shape == (64,)
        torch.testing.assert_close(z, x, **TOL)
    td3_math.critic_loss(*q_sep, y).backward()
    td3_math.critic_loss(*q_bat, y).backward()
    want = _stacked(sep, bat, "grad")
    for name, p in bat.named_parameters():
        torch.testing.assert_close(p.grad, want[name], **TOL)


@pytest.mark.parametrize("hidden", HIDDEN)
def test_q1_only_and_its_action_gradient_equal_the_first_critic(hidden):
    """The actor's loss -Q1(s, mu(s)): same value, same gradient into the action (what the actor learns
    from), same gradient into Q1's weights and none into Q2's."""
    sep, bat = _pair(hidden)
    s, a, _ = _batch()
    a_sep, a_bat = a.clone().requires_grad_(True), a.clone().requires_grad_(True)
    l_sep, l_bat = -sep.q1_only(s, a_sep).mean(), -bat.q1_only(s, a_bat).mean()
    torch.testing.assert_close(l_bat, l_sep, **TOL)
    l_sep.backward()
    l_bat.backward()
    torch.testing.assert_close(a_bat.grad, a_sep.grad, **TOL)
    lin1 = [m for m in sep.q1 if isinstance(m, torch.nn.Linear)]
    for i in range(bat.n_layers):
        torch.testing.assert_close(bat.weights[i].grad[0], lin1[i].weight.grad, **TOL)
        assert torch.all(bat.weights[i].grad[1] == 0)
        torch.testing.assert_close(bat.biases[i].grad[0], lin1[i].bias.grad, **TOL)


def test_adam_trajectories_match_and_the_old_adam_state_converts():
    hidden = [32, 24]
    sep, bat = _pair(hidden)
    o_sep, o_bat = make_adam(sep.parameters(), 1e-2), make_adam(bat.parameters(), 1e-2)
    for step in range(4):
        s, a, y = _batch(seed=10 + step)
        for m, o in ((sep, o_sep), (bat, o_bat)):
            o.zero_grad(set_to_none=True)
            td3_math.critic_loss(*m(s, a), y).backward()
            o.step()
    want = _stacked(sep, bat)
    for name, p in bat.named_parameters():
        torch.testing.assert_close(p.data, want[name], rtol=1e-5, atol=1e-6)
    # the separate critics' Adam state, converted, is the batched optimizer's own
    conv = stack_critic_adam_state(copy.deepcopy(o_sep.state_dict()), bat.n_layers)
    own = o_bat.state_dict()
    assert conv["param_groups"][0]["params"] == own["param_groups"][0]["params"]
    for j, entry in own["state"].items():
        for key, v in entry.items():
            torch.testing.assert_close(torch.as_tensor(conv["state"][j][key]), v, rtol=1e-5, atol=1e-7)
    fresh = make_adam(bat.parameters(), 1e-2)
    fresh.load_state_dict(conv)  # loads (shapes and counts fit)
    with pytest.raises(ValueError, match="not a TwinQ Adam state"):
        stack_critic_adam_state(own, bat.n_layers)


def test_separate_critic_weights_load_into_the_batched_critic():
    sep, _ = _pair([16, 8], seed=3)
    _, bat = _pair([16, 8], seed=4)  # other weights
    sd = {f"critic.{k}": v for k, v in sep.state_dict().items()}
    holder = torch.nn.Module()
    holder.critic = bat
    holder.load_state_dict(sd)  # strict: every old key mapped, nothing left over
    s, a, _ = _batch()
    for x, z in zip(sep(s, a), bat(s, a)):
        torch.testing.assert_close(z, x, **TOL)
    half = {k: v for k, v in sd.items() if not k.startswith("critic.q2.0.")}
    with pytest.raises(RuntimeError, match="Missing key"):
        holder.load_state_dict(half)


def test_checkpoint_of_separate_critics_restores_into_batched(ray_session, tmp_path):
    """An algorithm with the separate critics (the format of every checkpoint before issue 20), saved and
    restored into one with the batched critic: same Q values, same Adam moments; and a fractional
    ``updates_per_env_step`` takes one update per 1 / ratio env steps."""
    from rllib_depoint.policies import make_algorithm_config

    small = {"td3.hidden": [32, 24], "td3.batch_size": 64, "td3.warmup_steps": 200, "estimator.hidden": 16,
             "td3.updates_per_env_step": 0.25}
    old = make_algorithm_config("env/parabolic_1d.yaml", "policies/centralized.yaml", seed=0,
                                env_steps_per_iteration=400, minibatches_per_update=10, **small)
    old.training(batched_critics=False)
    algo = old.build_algo()
    algo.train()
    learner = algo.learner_group._learner
    assert isinstance(learner._team.critic, TwinQ)
    assert learner._num_critic_updates == (400 - 200) // 4  # 0.25 updates per env step after warm-up
    algo.save_to_path(str(tmp_path / "ckpt"))
    team = learner._team
    s = torch.randn(7, team.featurizer.state_dim)
    a = torch.rand(7, algo._layout.n_pos) * 2 - 1
    with torch.no_grad():
        want = [team.critic(s, a), team.target_critic(s, a)]
    exp_avg = {k: v["exp_avg"].clone() for k, v in learner.get_optimizer("default_policy", "critic")
               .state_dict()["state"].items()}
    algo.stop()

    new = make_algorithm_config("env/parabolic_1d.yaml", "policies/centralized.yaml", seed=0,
                                env_steps_per_iteration=400, minibatches_per_update=10, **small)
    algo2 = new.build_algo()
    algo2.restore_from_path(str(tmp_path / "ckpt"))
    team2 = algo2.learner_group._learner._team
    assert isinstance(team2.critic, BatchedTwinQ)
    with torch.no_grad():
        got = [team2.critic(s, a), team2.target_critic(s, a)]
    for w, g in zip(want, got):
        for x, z in zip(w, g):
            np.testing.assert_allclose(z.numpy(), x.numpy(), rtol=1e-6, atol=1e-6)
    state = algo2.learner_group._learner.get_optimizer("default_policy", "critic").state_dict()["state"]
    n = team2.critic.n_layers
    for j in range(n):  # stacked weight j = old tensors 2j (Q1) and 2n + 2j (Q2)
        torch.testing.assert_close(state[j]["exp_avg"], torch.stack([exp_avg[2 * j], exp_avg[2 * n + 2 * j]]))
    algo2.train()  # and it trains on
    algo2.stop()


def test_default_implementation_follows_the_measured_width_rule():
    from rllib_depoint.policies.critics import BATCHED_MAX_WIDTH, make_twin_critic, use_batched_critics

    assert use_batched_critics([64, 64]) and use_batched_critics([BATCHED_MAX_WIDTH])
    assert not use_batched_critics([256, 256]) and not use_batched_critics([64, BATCHED_MAX_WIDTH + 1])
    assert use_batched_critics([256, 256], True) and not use_batched_critics([64, 64], False)
    assert isinstance(make_twin_critic(4, 2, [64, 64], use_batched_critics([64, 64])), BatchedTwinQ)
    assert isinstance(make_twin_critic(4, 2, [256, 256], use_batched_critics([256, 256])), TwinQ)
