"""Where the shipped YAMLs live, and the one resolver every command uses to find a scenario, a policy, a
measurement-system setting or a sweep.

Layout.  The user-facing folders at the repository root -- ``env/`` (scenarios, and ``env/settings/``),
``policies/`` and ``tune/`` -- are the single source of these files: users edit them, pass them as paths
(``--env env/parabolic_1d.yaml``), Ray jobs upload them with ``--working-dir .``, and other engineers'
tools read them there.  The package reaches them through ``rllib_depoint/configs/``, whose entries are
relative symlinks to those folders (``configs/env -> ../../env`` ...), declared as package data in
``pyproject.toml``: building a wheel copies the files behind the links into the package, so an installed
``rllib_depoint`` carries real copies and finds them with ``importlib.resources``, while a checkout (and
its editable install) reads the root folders themselves -- no second copy to keep in sync, and no
package-dir remapping that editable installs and ``find_packages`` would have to know about.  If a
platform or a packaging step drops the links (a Windows checkout, an archive without symlinks), the
resolver falls back to the root folders beside the package.

Resolution (``resolve``): a path that names an existing file is used as given (relative to the current
folder); otherwise a bare name (``parabolic_1d``, ``parabolic_1d.yaml``) or a path into the shipped folder
(``env/parabolic_1d.yaml``, ``policies/centralized.yaml``, ``tune/network.yaml``) names the shipped file,
so the same command line works in a checkout and from any folder once the wheel is installed.
"""

from __future__ import annotations

import argparse
from importlib import resources as _res
from pathlib import Path

from .errors import UserInputError

#: kind -> its folder inside ``rllib_depoint/configs`` (and at the repository root)
FOLDERS = {"scenario": "env", "policy": "policies", "setting": "env/settings", "sweep": "tune"}
#: the shipped setting every command and the library apply unless told otherwise (env/settings.py has the
#: rule; here, in the base layer, so that modules which must stay light, like the sweep schema, can name it)
DEFAULT_SETTING = "project"
#: what the user calls each kind in messages and flags
LABELS = {"scenario": "scenario (--env)", "policy": "policy (--policy)", "setting": "setting (--setting)",
          "sweep": "sweep"}


def _package_root() -> Path:
    return Path(str(_res.files("rllib_depoint")))


def shipped_dir(kind: str) -> Path:
    """The folder of the shipped YAMLs of ``kind`` (``scenario``, ``policy``, ``setting``, ``sweep``)."""
    if kind not in FOLDERS:
        raise ValueError(f"kind must be one of {', '.join(FOLDERS)}, got {kind!r}")
    packaged = _package_root() / "configs" / FOLDERS[kind]
    if packaged.is_dir():
        return packaged
    return _package_root().parent / FOLDERS[kind]  # a checkout whose symlinks were not kept


def shipped_names(kind: str) -> list[str]:
    """Stems of the shipped YAMLs of ``kind``, sorted (``["parabolic_1d", "parabolic_2d", ...]``)."""
    folder = shipped_dir(kind)
    return sorted(p.stem for p in folder.glob("*.yaml")) if folder.is_dir() else []


def shipped_path(kind: str, name: str) -> Path | None:
    """The shipped file ``name`` (a stem, or a stem + .yaml) of ``kind``, or None."""
    stem = name[:-5] if name.endswith(".yaml") else name
    path = shipped_dir(kind) / f"{stem}.yaml"
    return path if path.is_file() else None


def resolve(name_or_path: str | Path, kind: str) -> Path:
    """The YAML file a user means by ``name_or_path`` (see the module docstring); ``UserInputError``
    naming the shipped choices when there is none."""
    text = str(name_or_path)
    p = Path(text).expanduser()
    if p.is_file():
        return p
    folder = Path(FOLDERS[kind])
    parent = p.parent
    bare = parent == Path(".") or parent == folder or parent.parts[-len(folder.parts):] == folder.parts
    if bare and not p.is_absolute():
        found = shipped_path(kind, p.name)
        if found is not None:
            return found.resolve()  # in a checkout: the root folder's file behind the package's link
    names = shipped_names(kind)
    raise UserInputError(f"{LABELS[kind]} {text!r} does not exist: not a file here, and not a shipped "
                         f"{kind} (shipped: {', '.join(names) or 'none'}; give a path or one of these names)")


def arg_type(kind: str):
    """An argparse ``type=`` that resolves a path or shipped name of ``kind`` to a file path (str); a
    bad one is an argparse error (exit 2) naming the shipped choices."""

    def convert(text: str) -> str:
        try:
            return str(resolve(text, kind))
        except UserInputError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = f"{kind}_file"
    return convert


def default_scenario() -> str:
    """The scenario a command uses when none is given (``demo``): the 1D parabolic dish."""
    return str(resolve("parabolic_1d", "scenario"))


def default_policy() -> str:
    """The policy structure a command uses when none is given (``demo``): fully centralized."""
    return str(resolve("centralized", "policy"))
