"""argparse types shared by the CLI's commands: a bad flag value ends in argparse's usage error (exit 2)
naming the flag and what it allows."""

from __future__ import annotations

import argparse
import math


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


def finite_float(minimum: float | None = None, maximum: float | None = None, *, open_min: bool = False):
    """An argparse type for a finite float in [minimum, maximum] (``open_min``: > minimum): ``nan``,
    ``inf`` and values out of range end in the usage error (exit 2) naming the flag.  Every float flag of
    every command uses it: ``float`` alone accepts ``nan`` (a ``--checkpoint-every-s nan`` never saved a
    checkpoint: every comparison with NaN is false)."""
    low = "" if minimum is None else (f"> {minimum:g}" if open_min else f">= {minimum:g}")
    high = "" if maximum is None else f"<= {maximum:g}"
    wanted = "a finite number" + (f" {low}" if low else "") + (f" and {high}" if low and high else
                                                              f" {high}" if high else "")

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {wanted}, got {text!r}") from None
        if not math.isfinite(value) or (minimum is not None and (value <= minimum if open_min else value < minimum)) \
                or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(f"expected {wanted}, got {text!r}")
        return value

    parse.__name__ = "finite_float"  # argparse names the type in "invalid <name> value" messages
    return parse


#: ``--checkpoint-every-s`` (seconds; 0: a checkpoint after every iteration, which loses nothing and is what
#: the fault tests use; nan, inf and negative values are refused)
non_negative_finite_float = finite_float(0.0)
#: a finite number > 0 (e.g. a rate, a duration that must pass)
positive_finite_float = finite_float(0.0, open_min=True)
