"""The distributions of a sweep's search space (``space.policy`` / ``space.scenario`` in ``tune/*.yaml``):
``uniform`` / ``loguniform`` (floats), ``int`` (optional ``log``), ``choice`` and the conditional ``layers``.
Read by the sweep schema (``config.py``), its corner checks (``corners.py``), the Optuna space
(``space.py``) and the report."""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import Field, model_validator

from ..config_utils import Finite, StrictModel

Primitive = Union[bool, int, Finite, str, None]


class _Range(StrictModel):
    #: finite; the searched field's own range bounds them (the corners are loaded: tune/corners.py)
    low: Finite
    high: Finite

    @model_validator(mode="after")
    def _ordered(self):
        if not self.low < self.high:
            what = "empty" if self.low == self.high else "inverted"
            raise ValueError(f"{what} range: low ({self.low}) must be below high ({self.high}); a single value "
                             f"belongs in `fixed`, not in `space`")
        return self


class Uniform(_Range):
    dist: Literal["uniform"]


class LogUniform(_Range):
    dist: Literal["loguniform"]

    @model_validator(mode="after")
    def _positive(self):
        if self.low <= 0:
            raise ValueError(f"loguniform needs low > 0 (got {self.low})")
        return self


class IntRange(StrictModel):
    dist: Literal["int"]
    low: int
    high: int
    log: bool = False

    @model_validator(mode="after")
    def _ordered(self):
        if not self.low < self.high:
            what = "empty" if self.low == self.high else "inverted"
            raise ValueError(f"{what} range: low ({self.low}) must be below high ({self.high})")
        if self.log and self.low < 1:
            raise ValueError(f"int with log: true needs low >= 1 (got {self.low})")
        return self


class Choice(StrictModel):
    dist: Literal["choice"]
    values: list[Primitive] = Field(min_length=2)

    @model_validator(mode="after")
    def _distinct(self):
        if len({repr(v) for v in self.values}) != len(self.values):
            raise ValueError(f"choice values must be distinct (got {self.values})")
        return self


class LayerCount(StrictModel):
    low: int = Field(ge=1, le=8)
    high: int = Field(ge=1, le=8)

    @model_validator(mode="after")
    def _ordered(self):
        if not self.low < self.high:
            what = "empty" if self.low == self.high else "inverted"
            raise ValueError(f"{what} range: low ({self.low}) must be below high ({self.high})")
        return self


Width = Annotated[Union[IntRange, Choice], Field(discriminator="dist")]


class Layers(StrictModel):
    """Conditional space: ``layers`` layers, then a width per layer (sampled only for layers that exist)."""

    dist: Literal["layers"]
    layers: LayerCount
    width: Width

    @model_validator(mode="after")
    def _int_widths(self):
        if isinstance(self.width, Choice) and not all(
                isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in self.width.values):
            raise ValueError(f"layer widths must be positive integers (got {self.width.values})")
        if isinstance(self.width, IntRange) and self.width.low < 1:
            raise ValueError(f"layer widths must be positive integers (got low {self.width.low})")
        return self


Distribution = Annotated[Union[Uniform, LogUniform, IntRange, Choice, Layers], Field(discriminator="dist")]
DISTRIBUTIONS = ("uniform", "loguniform", "int", "choice", "layers")
