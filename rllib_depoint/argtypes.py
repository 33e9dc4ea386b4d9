"""argparse types shared by the CLI's commands: a bad flag value ends in argparse's usage error (exit 2)
naming the flag and what it allows."""

from __future__ import annotations

import argparse


def _int_at_least(minimum: int, wanted: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {wanted}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {wanted}, got {value}")
        return value

    return parse


#: ``--episodes``, ``--steps``, ``--seeds``, ``--trials`` ...
positive_int = _int_at_least(1, "a positive integer")
#: ``--num-env-runners``
non_negative_int = _int_at_least(0, "an integer >= 0")
