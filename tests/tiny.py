"""The tiny trainings' pieces, one copy for every test that trains for plumbing (resume, faults, sockets, jobs,
sweeps, the CLI), not for learning: a scenario with short episodes and the policy overrides that make a
training take seconds."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
POLICY = str(ROOT / "policies" / "centralized.yaml")
#: small nets, 200 warm-up steps, a 4-episode residual gate (the gate has its own tests: test_residual_gate.py),
#: a quarter TD3 update per env step, 2 GRU epochs, and one env per runner: an iteration is then one 200-step
#: episode, which the step and checkpoint counts of these tests assume (the shipped YAMLs step 4 envs)
TINY = ["--set", "td3.warmup_steps=200", "--set", "td3.hidden=[32, 32]", "--set", "estimator.hidden=16",
        "--set", "residual_gate.episodes=4", "--set", "td3.updates_per_env_step=0.25", "--set", "estimator.epochs=2",
        "--set", "env_runners.num_envs_per_env_runner=1"]


def short_env(folder: Path, length: int = 200) -> str:
    """env/parabolic_1d.yaml with ``length``-step episodes, written into ``folder`` (its path)."""
    text = (ROOT / "env" / "parabolic_1d.yaml").read_text()
    assert "length: 1000" in text
    path = Path(folder) / "short.yaml"
    path.write_text(text.replace("length: 1000", f"length: {length}"))
    return str(path)
