"""The corners of a sweep's search space: the combinations of searched values a sweep's check loads the base
scenario (and policy) with, so that a cross-field constraint (``reward.start_step < episode.length``) a
sample could break fails ``config validate`` and ``depoint sweep`` before Tune starts, not on the first bad
trial after it did.

A numeric range (``uniform``, ``loguniform``, ``int``) contributes its two ends, a ``choice`` each of its
values, a ``layers`` space its fewest and most layers at its narrowest and widest width.  Every
cross-field constraint of the schemas is monotone in each numeric field (an upper or lower bound that
depends on the others), so it holds on the whole box when it holds at its corners.  All combinations are
checked while there are at most ``MAX_CORNERS``; beyond that, all 2^k corners of the numeric ranges (up to
``MAX_CORNERS`` of them) with the categorical fields at their first value, then each categorical value in
turn over the numeric corners' extremes (all lows, all highs).
"""

from __future__ import annotations

import itertools
import math
from typing import Any

from ..errors import ConfigError
from .distributions import Choice, IntRange, Layers, LogUniform, Uniform

#: at most this many combinations per kind (policy, scenario): ~1-3 ms each
MAX_CORNERS = 1024


def corner_values(dist) -> list[Any]:
    """The values of a distribution its corners combine (see the module docstring)."""
    if isinstance(dist, (Uniform, LogUniform, IntRange)):
        return [dist.low, dist.high]
    if isinstance(dist, Choice):
        return list(dist.values)
    widths = corner_values(dist.width)  # a layers space
    return [[w] * n for n in (dist.layers.low, dist.layers.high) for w in (min(widths), max(widths))]


def corners(space: dict[str, Any]) -> list[dict[str, Any]]:
    """The combinations ``{field: value}`` of a kind's searched fields to check (module docstring)."""
    fields = list(space)
    values = {f: corner_values(space[f]) for f in fields}
    if math.prod(len(v) for v in values.values()) <= MAX_CORNERS:
        return [dict(zip(fields, combo)) for combo in itertools.product(*(values[f] for f in fields))]
    numeric = [f for f in fields if not isinstance(space[f], (Choice, Layers))]
    other = [f for f in fields if f not in numeric]
    first = {f: values[f][0] for f in other}
    out = [{**first, **dict(zip(numeric, combo))}
           for combo in itertools.islice(itertools.product(*(values[f] for f in numeric)), MAX_CORNERS)]
    for f in other:
        for v in values[f][1:]:
            for end in (0, 1):
                out.append({**first, f: v, **{n: values[n][end] for n in numeric}})
    return out


def check_corners(kind: str, space: dict[str, Any], loader, where: str) -> None:
    """Load the base ``kind`` (``loader(**values)``) at every corner of ``space``; ``ConfigError`` naming
    the searched fields and the corner that fails."""
    if len(space) < 2:
        return  # one field: its values alone, which check_fields tried first
    for corner in corners(space):
        try:
            loader(**corner)
        except ConfigError as exc:
            detail = str(exc).split("\n", 1)[-1].strip()
            at = ", ".join(f"{f}={v!r}" for f, v in corner.items())
            raise ConfigError(
                f"invalid configuration in {where}:\n  space.{kind} ({', '.join(corner)}): the base {kind} does "
                f"not accept the corner {at} of the "
                f"searched ranges, so a trial sampled there would fail after Tune started; allowed: ranges "
                f"whose every combination the {kind} accepts:\n    " + detail.replace("\n", "\n    ")) from None
