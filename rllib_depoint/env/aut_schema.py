"""The antenna-under-test sections of the scenario schema (``aut:`` in ``env/*.yaml``; env/schema.py holds the
rest): a parabolic dish, a uniform linear or planar array steered to an evaluation angle, or a measured
pattern file, told apart by ``kind``."""

from __future__ import annotations

import math
from typing import Annotated, Literal, Union

from pydantic import Field

from ..config_utils import Finite, StrictModel
from .limits import DISH_U3, SCAN_LIMIT_DEG, SPEED_OF_LIGHT_M_S


class ParabolicAUT(StrictModel):
    """Parabolic dish, (1 - r^2)^p aperture illumination."""

    kind: Literal["parabolic"] = Field("parabolic", description="AUT type: a parabolic reflector dish")
    diameter_m: Finite = Field(0.6, gt=0, le=30, description="dish diameter, metres, (0, 30]")
    frequency_hz: Finite = Field(14.25e9, ge=1e8, le=3e11,
                                description="carrier frequency, Hz, [1e8, 3e11] (0.1-300 GHz; Ku band 14.25e9)")
    taper_p: int = Field(1, ge=0, le=4, description="aperture illumination exponent p of (1 - r^2)^p, 0..4 "
                                                    "(0 uniform: HPBW 58.9 lambda/D deg; 1: 72.7 lambda/D)")

    def hpbw_deg(self) -> float | None:
        """Full half-power beamwidth (degrees) of the dish; None where it never drops 3 dB (a dish too
        small for its wavelength)."""
        s = DISH_U3[self.taper_p] * (SPEED_OF_LIGHT_M_S / self.frequency_hz) / (math.pi * self.diameter_m)
        return 2.0 * math.degrees(math.asin(s)) if s < 1.0 else None


_Taper = Literal["uniform", "taylor"]
_TAPER_DOC = "element weighting: uniform, or taylor (nbar 4) at taylor_sidelobe_db"
_SLL_DOC = "Taylor taper's sidelobe level, dB below the peak, [-80, -15] (used with taper: taylor)"
_Q_DOC = ("element pattern exponent q, [0, 10]: the element amplitude goes as cos^q of the angle from the "
          "array normal (power as cos^2q), 0 = isotropic elements")
_SPACING_DOC = "element spacing, wavelengths, (0, 4] (>= 1 puts grating lobes in visible space)"


class ULAAUT(StrictModel):
    """Uniform linear array steered to ``evaluation_angle_deg`` + de-pointing (1D only)."""

    kind: Literal["ula"] = Field("ula", description="AUT type: a 1D electronically steered uniform linear array")
    n_elements: int = Field(16, ge=2, le=512, description="number of array elements, 2..512")
    spacing_wl: Finite = Field(0.5, gt=0, le=4, description=_SPACING_DOC)
    taper: _Taper = Field("uniform", description=_TAPER_DOC)
    taylor_sidelobe_db: Finite = Field(-30.0, ge=-80, le=-15, description=_SLL_DOC)
    element_exponent_q: Finite = Field(1.0, ge=0, le=10, description=_Q_DOC)
    evaluation_angle_deg: Finite = Field(5.0, ge=-SCAN_LIMIT_DEG, le=SCAN_LIMIT_DEG,
                                        description="steering angle the array is evaluated at, degrees from "
                                                    "the array normal, [-60, 60]; the beam is steered to it "
                                                    "+ the de-pointing, which must stay inside the scan range")


class URAAUT(StrictModel):
    """Rectangular planar array (2D electronically steered)."""

    kind: Literal["ura"] = Field("ura", description="AUT type: a 2D electronically steered rectangular array")
    n_x: int = Field(12, ge=2, le=128, description="elements along azimuth, 2..128")
    n_y: int = Field(12, ge=2, le=128, description="elements along elevation, 2..128")
    spacing_wl: Finite = Field(0.5, gt=0, le=4, description=_SPACING_DOC)
    taper: _Taper = Field("uniform", description=_TAPER_DOC)
    taylor_sidelobe_db: Finite = Field(-30.0, ge=-80, le=-15, description=_SLL_DOC)
    element_exponent_q: Finite = Field(1.0, ge=0, le=10, description=_Q_DOC)
    evaluation_angle_deg: tuple[Annotated[Finite, Field(ge=-SCAN_LIMIT_DEG, le=SCAN_LIMIT_DEG)],
                                Annotated[Finite, Field(ge=-SCAN_LIMIT_DEG, le=SCAN_LIMIT_DEG)]] = Field(
        (0.0, 5.0), description="(azimuth, elevation) the array is evaluated at, degrees, each in [-60, 60]; "
                                "the steered beam (+ de-pointing) must stay inside the 60 deg scan range")


class MeasuredAUT(StrictModel):
    """A measured pattern file (CSV or NPZ, see ``rllib_depoint.physics.pattern_file``)."""

    kind: Literal["measured"] = Field("measured", description="AUT type: a measured pattern file")
    path: str = Field(min_length=1, description="pattern file (.csv or .npz; physics/pattern_file.py has the "
                                                "layouts), relative to the scenario YAML's folder or absolute")
    candidate_step_deg: Finite = Field(0.05, gt=0, le=1,
                                      description="spacing of the matcher's candidate de-pointings, degrees, "
                                                  "(0, 1]")


AUTConfig = Annotated[Union[ParabolicAUT, ULAAUT, URAAUT, MeasuredAUT], Field(discriminator="kind")]
