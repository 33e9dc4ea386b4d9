"""The column layout of one observation row: the one definition the env, the networks, RLlib's module
configs and exported policies share."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .config import ScenarioConfig


@dataclass(frozen=True)
class ObsLayout:
    """Columns of one observation row, in this order (degrees and dB):

    positions_deg (N*d, UAV-major) | powers_db (N) | eval_angle_deg (d, ESA only) |
    estimate_deg (d, ``observation.include_estimate``) | kalman_deg, kalman_std_deg (2 d,
    ``observation.include_kalman``)

    An observation is a block of ``history`` such rows (oldest first).
    """

    n_uavs: int
    dims: int
    history: int
    esa: bool = False
    has_estimate: bool = False
    has_kalman: bool = False

    @property
    def n_pos(self) -> int:
        return self.n_uavs * self.dims

    @property
    def positions(self) -> slice:
        return slice(0, self.n_pos)

    @property
    def powers(self) -> slice:
        return slice(self.n_pos, self.n_pos + self.n_uavs)

    @property
    def eval_angle(self) -> slice | None:
        at = self.powers.stop
        return slice(at, at + self.dims) if self.esa else None

    @property
    def estimate(self) -> slice | None:
        at = self.powers.stop + (self.dims if self.esa else 0)
        return slice(at, at + self.dims) if self.has_estimate else None

    @property
    def kalman(self) -> slice | None:
        """The Kalman tracker's filtered de-pointing (d columns); its std follows (``kalman_std``)."""
        if not self.has_kalman:
            return None
        at = self.estimate.stop
        return slice(at, at + self.dims)

    @property
    def kalman_std(self) -> slice | None:
        return None if self.kalman is None else slice(self.kalman.stop, self.kalman.stop + self.dims)

    @property
    def width(self) -> int:
        return self.n_pos + self.n_uavs + self.dims * (int(self.esa) + int(self.has_estimate)
                                                       + 2 * int(self.has_kalman))

    # names the networks use
    @property
    def n_features(self) -> int:
        return self.width

    @property
    def horizon(self) -> int:
        return self.history

    @property
    def estimate_at(self) -> int | None:
        return None if self.estimate is None else self.estimate.start

    @property
    def kalman_at(self) -> int | None:
        return None if self.kalman is None else self.kalman.start

    @property
    def anchor_at(self) -> int | None:
        """First column of the measurement the GRU refines and S-hat is anchored to: the Kalman tracker's
        estimate where the row has one, else the per-step match, else None."""
        return self.kalman_at if self.has_kalman else self.estimate_at

    def to_dict(self) -> dict[str, Any]:
        return {"n_uavs": self.n_uavs, "dims": self.dims, "history": self.history, "esa": self.esa,
                "has_estimate": self.has_estimate, "has_kalman": self.has_kalman, "width": self.width}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ObsLayout:
        """From ``to_dict`` (or the older {n_uavs, dims, n_features, horizon, estimate_at} form)."""
        if "history" in data:
            lay = cls(int(data["n_uavs"]), int(data["dims"]), int(data["history"]), bool(data["esa"]),
                      bool(data["has_estimate"]), bool(data.get("has_kalman", False)))
        else:
            n, d = int(data["n_uavs"]), int(data["dims"])
            has_est = data.get("estimate_at") is not None
            esa = int(data["n_features"]) - n * d - n - (d if has_est else 0) == d
            lay = cls(n, d, int(data["horizon"]), esa, has_est)
        if "width" in data and int(data["width"]) != lay.width:
            raise ValueError(f"layout width {data['width']} does not match its columns ({lay.width})")
        return lay


def obs_layout(cfg: ScenarioConfig) -> ObsLayout:
    return ObsLayout(cfg.geometry.n_uavs, cfg.geometry.dims, cfg.episode.history,
                     esa=cfg.aut.kind in ("ula", "ura"), has_estimate=cfg.observation.include_estimate,
                     has_kalman=cfg.observation.include_kalman)
