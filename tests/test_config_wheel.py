"""Works when installed, not only from a checkout (issue 9): build the wheel, install it into a fresh venv
outside the checkout, and run ``depoint config validate``, ``depoint baseline`` and a tiny ``depoint train``
there from a folder outside the checkout, with shipped YAMLs named by bare name and by their folder path.

The fresh venv gets the package from the wheel only (``pip install --no-deps``); its heavy dependencies
(ray, torch, ...) come from the project venv's site-packages through a ``.pth`` line, which appends that
folder *after* the fresh venv's own site-packages and does not run the project venv's own ``.pth`` files
(so the checkout's editable-install finder is not active there): nothing is downloaded, and
``rllib_depoint`` is imported from the wheel, which the test asserts.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

pytestmark = pytest.mark.system  # a wheel build and a fresh venv (CONTRIBUTING.md: tiers)

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "rllib_depoint", "env", "policies", "tune")


def _run(cmd: list[str], cwd: Path, env: dict, timeout: int = 600) -> subprocess.CompletedProcess:
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, f"{cmd}: exit {res.returncode}\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
    return res


def test_wheel_installs_and_runs_outside_the_checkout(tmp_path):
    # 1. build from a copy of the sources (the checkout gets no build/ or egg-info of the test's)
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, symlinks=True, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(path, src / name)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "RAY_ADDRESS")}
    built = _run([sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(tmp_path / "dist"),
                  str(src)], cwd=tmp_path, env=env)
    # the project's metadata is current: setuptools warns of nothing deprecated (license as an SPDX string)
    assert "deprecat" not in (built.stdout + built.stderr).lower(), built.stdout[-3000:] + built.stderr[-3000:]
    wheel = next((tmp_path / "dist").glob("rllib_depoint-*.whl"))
    import zipfile

    names = zipfile.ZipFile(wheel).namelist()
    for shipped in ("configs/env/parabolic_1d.yaml", "configs/env/settings/project.yaml",
                    "configs/policies/centralized.yaml", "configs/tune/network.yaml"):
        assert f"rllib_depoint/{shipped}" in names

    # 2. a fresh venv with the wheel alone; dependencies from the project venv, after its own site-packages
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=tmp_path, env=env)
    py = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index", "-q", str(wheel)],
         cwd=tmp_path, env=env)
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     cwd=tmp_path, env=env).stdout.strip())
    (site / "zz_project_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")

    work = tmp_path / "elsewhere"  # outside the checkout: no env/, policies/ or tune/ here
    work.mkdir()
    loc = _run([str(py), "-c", "import rllib_depoint, ray, torch; print(rllib_depoint.__file__)"], cwd=work, env=env)
    assert Path(loc.stdout.strip()).is_relative_to(venv), loc.stdout
    assert not Path(loc.stdout.strip()).is_relative_to(ROOT)
    depoint = str(venv / "bin" / "depoint")

    # 3. shipped YAMLs by name and by folder path, from the installed package
    out = _run([depoint, "config", "validate", "tune/network.yaml"], cwd=work, env=env).stdout
    assert out.startswith("ok: ") and str(venv) in out and "sweep 'network'" in out
    out = _run([depoint, "config", "show", "--env", "ula_1d", "--json"], cwd=work, env=env).stdout
    assert json.loads(out)["scenario"]["aut.n_elements"] == {"value": 20, "source": "yaml"}

    # 4. depoint baseline
    out = _run([depoint, "baseline", "--env", "parabolic_1d", "--controller", "static", "--episodes", "2",
                "--out", "baseline"], cwd=work, env=env).stdout
    assert out.splitlines()[0] == "baseline: static on parabolic_1d, setting project, 2 test episodes"
    assert (work / "baseline" / "baseline.csv").is_file()

    # 5. a tiny depoint train (its own local Ray), in the default setting, with a scenario given as a path
    # into the shipped folder and a policy by bare name
    res = _run([depoint, "train", "--env", "env/parabolic_1d.yaml", "--policy", "centralized", "--steps", "200",
                "--env-set", "episode.length=100", "--set", "td3.warmup_steps=100", "--set", "td3.hidden=[16]",
                "--set", "estimator.hidden=8", "--set", "estimator.epochs=1", "--set", "residual_gate.episodes=4",
                "--no-progress", "--no-track",
                "--out", "run"], cwd=work, env=env, timeout=900)
    assert res.stdout.splitlines()[0].startswith("train: centralized (centralized) on parabolic_1d, setting project")
    saved = json.loads((work / "run" / "config.json").read_text())
    assert saved["setting"] == "project" and saved["scenario"]["action"]["mode"] == "offset"
    assert (work / "run" / "metrics.csv").is_file() and (work / "run" / "checkpoints").is_dir()
