"""TD3 update rules against hand-computed tensors (Fujimoto et al. 2018, Alg. 1)."""

import copy

import pytest
import torch

from rllib_depoint.policies import td3_math
from rllib_depoint.policies.nets import TwinQ


def test_clipped_double_q_target_takes_min_and_bootstraps_truncation():
    r = torch.tensor([1.0, -0.5, 0.0])
    q1 = torch.tensor([2.0, 1.0, -3.0])
    q2 = torch.tensor([1.5, 4.0, -1.0])
    term = torch.tensor([0.0, 0.0, 1.0])
    y = td3_math.clipped_double_q_target(r, q1, q2, gamma=0.9, terminated=term)
    # min(2, 1.5)=1.5 -> 1 + .9*1.5; min(1, 4)=1 -> -.5 + .9; terminal row: reward only
    assert torch.allclose(y, torch.tensor([1.0 + 0.9 * 1.5, -0.5 + 0.9 * 1.0, 0.0]))


def test_target_smoothing_clips_noise_then_action():
    a = torch.tensor([[0.0, 0.9, -0.95, 0.3]])
    noise = torch.tensor([[0.7, 0.3, -0.2, -0.1]])
    out = td3_math.smoothed_target_action(a, noise_std=0.2, noise_clip=0.5, noise=noise)
    # noise clipped to [-.5, .5] first: .5, .3, -.2, -.1; then the sum clipped to [-1, 1]
    assert torch.allclose(out, torch.tensor([[0.5, 1.0, -1.0, 0.2]]))


def test_target_smoothing_noise_statistics():
    torch.manual_seed(0)
    a = torch.zeros(200_000, 1)
    out = td3_math.smoothed_target_action(a, noise_std=0.2, noise_clip=0.5)
    assert out.abs().max() <= 0.5 + 1e-6
    assert abs(float(out.std()) - 0.2) < 0.01  # clipping at 2.5 sigma barely changes the spread


def test_policy_delay_every_second_critic_update():
    steps = [td3_math.is_policy_update_step(i, 2) for i in range(1, 7)]
    assert steps == [False, True, False, True, False, True]
    assert all(td3_math.is_policy_update_step(i, 1) for i in range(1, 5))


def test_polyak_update_matches_formula():
    main = [torch.tensor([1.0, 2.0]), torch.tensor([[4.0]])]
    target = [torch.tensor([0.0, 0.0]), torch.tensor([[2.0]])]
    td3_math.polyak_update(main, target, tau=0.25)
    assert torch.allclose(target[0], torch.tensor([0.25, 0.5]))
    assert torch.allclose(target[1], torch.tensor([[2.5]]))  # .25*4 + .75*2


def test_critic_loss_sums_both_heads():
    q1, q2, y = torch.tensor([1.0, 2.0]), torch.tensor([0.0, 0.0]), torch.tensor([0.0, 1.0])
    # mse(q1,y) = (1 + 1)/2 = 1, mse(q2,y) = (0 + 1)/2 = .5
    assert float(td3_math.critic_loss(q1, q2, y)) == pytest.approx(1.5)


def test_twin_q_heads_are_independent():
    torch.manual_seed(0)
    q = TwinQ(3, 2, [8])
    s, a = torch.randn(5, 3), torch.randn(5, 2)
    q1, q2 = q(s, a)
    assert q1.shape == (5,) and not torch.allclose(q1, q2)
    assert torch.allclose(q.q1_only(s, a), q1)
    before = copy.deepcopy(q.q2.state_dict())
    q.q1_only(s, a).sum().backward()
    assert all(p.grad is None for p in q.q2.parameters())
    assert all(torch.equal(before[k], v) for k, v in q.q2.state_dict().items())
