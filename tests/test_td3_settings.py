"""RLlib settings and TD3: the ones this algorithm does not honour raise in ``TD3Config.validate()`` (naming
the setting and what to use instead) instead of being silently ignored, RLlib's defaults pass, and
``grad_clip`` / ``grad_clip_by`` bound the gradients every TD3, actor and GRU step applies (the arithmetic on
made-up gradients; the wiring in one training)."""

import pytest
import torch

from rllib_depoint.policies import make_algorithm_config

SCENARIO = "env/parabolic_1d.yaml"
TINY = {"td3.hidden": [16, 16], "td3.batch_size": 32, "td3.warmup_steps": 100, "estimator.hidden": 8}


def tiny_config(structure="centralized", **kw):
    return make_algorithm_config(SCENARIO, f"policies/{structure}.yaml", seed=2, env_steps_per_iteration=100,
                                 **{**TINY, **kw})


@pytest.mark.parametrize("structure", ["centralized", "ctde_joint"])
def test_defaults_validate(structure):
    cfg = tiny_config(structure)
    cfg.validate()
    if structure == "centralized":  # its one module named: nothing left out, nothing to complain about
        tiny_config(structure).multi_agent(policies_to_train=["default_policy"]).validate()


@pytest.mark.parametrize("setting, value, names", [
    ("lr", 1e-4, ["`lr`", "actor_lr", "critic_lr"]),
    ("lr", [[0, 1e-3], [1000, 1e-4]], ["`lr`", "actor_lr"]),  # a schedule
    ("train_batch_size", 512, ["`train_batch_size`", "train_batch_size_per_learner"]),
    ("num_epochs", 4, ["`num_epochs`", "updates_per_env_step"]),
    ("minibatch_size", 64, ["`minibatch_size`", "train_batch_size_per_learner", "minibatches_per_update"]),
    ("shuffle_batch_per_epoch", True, ["`shuffle_batch_per_epoch`"]),
    ("replay_buffer_config", {"type": "EpisodeReplayBuffer", "capacity": 1000},
     ["`replay_buffer_config`", "replay_buffer_capacity"]),
])
def test_ignored_training_settings_raise(setting, value, names):
    cfg = tiny_config().training(**{setting: value})
    with pytest.raises(ValueError) as err:
        cfg.validate()
    for name in names:
        assert name in str(err.value)


def test_ignored_learner_settings_raise():
    cfg = tiny_config().framework(torch_skip_nan_gradients=True)
    with pytest.raises(ValueError, match=r"`torch_skip_nan_gradients`.*skips a step whose loss is not finite"):
        cfg.validate()
    cfg = tiny_config().rl_module(model_config={"fcnet_hiddens": [8]})
    with pytest.raises(ValueError, match=r"`model_config`.*hidden"):
        cfg.validate()
    cfg = tiny_config().training(learner_connector=lambda *a, **k: [])
    with pytest.raises(ValueError, match=r"`learner_connector`"):
        cfg.validate()
    cfg = tiny_config().training(grad_clip=-1.0)
    with pytest.raises(ValueError, match="grad_clip must be > 0"):
        cfg.validate()


@pytest.mark.parametrize("structure, train", [
    ("ctde_joint", ["uav_0", "uav_1"]),  # the shared critic left out
    ("ctde_local", ["uav_0"]),
    ("centralized", []),  # trains nothing
])
def test_policies_to_train_that_leaves_out_a_module_raises(structure, train):
    cfg = tiny_config(structure).multi_agent(policies_to_train=train)
    with pytest.raises(ValueError, match=r"policies_to_train .*leaves out") as err:
        cfg.validate()
    assert "Leave policies_to_train at None" in str(err.value)
    cfg = tiny_config(structure).multi_agent(policies_to_train=lambda mid, batch=None: True)
    with pytest.raises(ValueError, match=r"policies_to_train \(a callable\)"):
        cfg.validate()


def _grad_recorder(opts):
    """Pre-step hooks: what each optimizer step applies (its parameters' gradients at step time)."""
    seen = []

    def hook(opt, args, kwargs):
        seen.append([p.grad.detach().clone() for g in opt.param_groups for p in g["params"] if p.grad is not None])

    for o in opts:
        o.register_step_pre_hook(hook)
    return seen


def _clip(grads: list[torch.Tensor], c, clip_by: str) -> list[torch.Tensor]:
    """``TD3TorchLearner._clip_gradients`` on parameters holding copies of ``grads`` (and one without a
    gradient, which it must leave alone)."""
    from types import SimpleNamespace

    from rllib_depoint.policies.learner import TD3TorchLearner

    params = [torch.nn.Parameter(torch.zeros(g.shape)) for g in grads] + [torch.nn.Parameter(torch.zeros(2))]
    for p, g in zip(params, grads):
        p.grad = g.clone()
    TD3TorchLearner._clip_gradients(SimpleNamespace(_grad_clip=c, _grad_clip_by=clip_by), params)
    assert params[-1].grad is None
    return [p.grad for p in params[:-1]]


@pytest.mark.parametrize("clip_by", ["value", "norm", "global_norm"])
@pytest.mark.parametrize("scale", [5.0, 1e-4])  # gradients far above the clip, and already inside it
def test_clip_gradients_is_rllibs_clip(clip_by, scale):
    """The arithmetic of grad_clip / grad_clip_by, on made-up gradients: the bound of each mode holds, and
    the result is RLlib's own ``clip_gradients`` (the semantics the setting promises)."""
    from ray.rllib.utils.torch_utils import clip_gradients

    gen = torch.Generator().manual_seed(0)
    grads = [torch.randn(shape, generator=gen) * scale for shape in [(3, 4), (5,), (2, 2)]]
    c = 0.1
    got = _clip([g.clone() for g in grads], c, clip_by)
    rllib = {str(i): g.clone() for i, g in enumerate(grads)}
    clip_gradients(rllib, grad_clip=c, grad_clip_by=clip_by)
    for mine, theirs in zip(got, rllib.values()):
        torch.testing.assert_close(mine, theirs, rtol=1e-6, atol=1e-9)
    unclipped = _clip([g.clone() for g in grads], None, clip_by)
    assert all(torch.equal(a, b) for a, b in zip(unclipped, grads))  # grad_clip None: untouched
    if scale < 1e-2:  # inside the clip already: untouched (up to global_norm's 1e-6 guard)
        for mine, g in zip(got, grads):
            torch.testing.assert_close(mine, g, rtol=1e-4, atol=0.0)
        return
    if clip_by == "value":
        assert all(torch.equal(m, g.clamp(-c, c)) for m, g in zip(got, grads))
        assert max(float(g.abs().max()) for g in grads) > 10 * c  # elements were clamped
    elif clip_by == "norm":
        assert all(float(g.norm()) == pytest.approx(c, rel=1e-6) for g in got)  # each was above c
    else:
        total = torch.linalg.vector_norm(torch.stack([g.norm() for g in got]))
        assert float(total) == pytest.approx(c, rel=1e-5)
        # scaled together: the directions are the gradients'
        ratio = [float(m.flatten()[0] / g.flatten()[0]) for m, g in zip(got, grads)]
        assert max(ratio) == pytest.approx(min(ratio), rel=1e-6)


def test_grad_clip_bounds_every_applied_gradient(ray_session):
    """The wiring: with ``grad_clip`` set, every optimizer step of a training (the critic, each UAV's actor
    on its own, the GRU) applies gradients clipped to it (ctde_joint, global_norm: the bound is per module
    and would fail for gradients clipped together or not at all; each optimizer's largest step is at the
    bound, so the gradients were above it). The arithmetic of each mode: test_clip_gradients_is_rllibs_clip."""
    c = 1e-3  # far below the gradients of a fresh critic, actor and GRU
    cfg = tiny_config("ctde_joint").training(grad_clip=c, grad_clip_by="global_norm")
    algo = cfg.build_algo()
    try:
        algo.train()  # warm-up rows; at the next iteration's start: normalizer fit and GRU pretraining
        learner = algo.learner_group._learner
        mid = cfg.critic_module_id()
        steps = {name: _grad_recorder([learner.get_optimizer(mid, name)]) for name in ("critic", "estimator")}
        for actor in cfg.actor_module_ids():
            steps[f"actor {actor}"] = _grad_recorder([learner.get_optimizer(actor, "actor")])
        assert len(steps) == 4  # critic, GRU, two actors
        algo._run_updates(20)  # 20 critic steps, 10 actor steps
        algo._train_estimator(100)  # GRU steps
        for name, seen in steps.items():
            assert seen, name
            totals = [float(torch.linalg.vector_norm(torch.stack([g.norm() for g in step]))) for step in seen]
            assert max(totals) <= c * (1 + 1e-5), name
            assert max(totals) >= c * (1 - 1e-3), name  # clipped, not small by themselves
    finally:
        algo.stop()
