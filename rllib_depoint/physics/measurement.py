"""Probe power measurements with SNR-characterised thermal noise.

Each probe receives r_k = a e^{j phi} + n_k, n_k ~ CN(0, N0), k = 1..K, with |a|^2 = SNR_peak * G (G the
linear AUT gain towards the probe, 1 on boresight).  It reports the noise-subtracted power estimate
P = mean_k |r_k|^2 - N0, normalised to the noiseless boresight power and expressed in dB.  Far off the beam
|a|^2 is small, the estimate is dominated by noise (the paper's "low EIRP" effect), and it is floored so a
dB value is never NaN or -inf.  Sampling uses the exact distribution: 2 sum_k |r_k|^2 / N0 is noncentral
chi-square with 2K degrees of freedom and noncentrality 2K |a|^2 / N0; it is drawn from 2K standard normals
(``measure_db_from_normals``), so the number of random draws does not depend on the gains.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DB_PER_NEPER_POWER = 10.0 / np.log(10.0)


@dataclass(frozen=True)
class ProbeNoise:
    """Noise model of one probe measurement.

    peak_snr_db: SNR (dB) a probe on the AUT's boresight sees in one sample.
    n_samples: K, samples averaged per power estimate.
    extra_sigma_db: additional Gaussian error in dB (range and probe calibration uncertainty).
    floor_db: lowest reportable power relative to the noise floor (dB); keeps the log finite.
    """

    peak_snr_db: float = 30.0
    n_samples: int = 1
    extra_sigma_db: float = 0.0
    floor_db: float = -20.0

    @property
    def peak_snr(self) -> float:
        return 10.0 ** (self.peak_snr_db / 10.0)

    @property
    def normals_per_measurement(self) -> int:
        """Standard normals one power estimate consumes: 2 per complex sample, 1 for the extra dB error
        (always drawn, so switching the extra error on does not change the thermal draws)."""
        return 2 * self.n_samples + 1

    def measure_db(self, gain_db: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy power (dB relative to noiseless boresight) for true gains ``gain_db``."""
        gain_db = np.asarray(gain_db, float)
        return self.measure_db_from_normals(gain_db, rng.standard_normal(gain_db.shape + (self.normals_per_measurement,)))

    def measure_db_from_normals(self, gain_db: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """The same measurement from given standard normals ``normals`` (..., 2K + 1).

        Each complex sample is r_k = sqrt(SNR) + n_k with n_k = (z_2k + j z_2k+1) / sqrt(2) ~ CN(0, 1) in
        units of N0 (the phase of the signal does not matter), so mean_k |r_k|^2 has exactly the noncentral
        chi-square law.  A fixed number of normals per measurement is what lets every controller meet the
        same noise draws (common random numbers), whatever gains its probes see.
        """
        snr = self.peak_snr * 10.0 ** (np.asarray(gain_db, float) / 10.0)
        k = self.n_samples
        z = np.asarray(normals, float)
        re = np.sqrt(snr)[..., None] + z[..., 0:2 * k:2] * np.sqrt(0.5)
        im = z[..., 1:2 * k:2] * np.sqrt(0.5)
        total = np.mean(re * re + im * im, axis=-1)  # mean |r|^2 in units of N0
        floor = 10.0 ** (self.floor_db / 10.0)
        power = np.maximum(total - 1.0, floor) / self.peak_snr
        out = 10.0 * np.log10(power)
        if self.extra_sigma_db > 0:
            out = out + self.extra_sigma_db * z[..., 2 * k]
        return out

    def sigma_db(self, gain_db: np.ndarray) -> np.ndarray:
        """Standard deviation (dB) of a measurement at ``gain_db``, first-order (delta method).

        Var(P) = (1 + 2 SNR) / K in units of N0^2, so sigma_dB = 4.343 sqrt((1 + 2 SNR) / K) / SNR.
        """
        snr = self.peak_snr * 10.0 ** (np.asarray(gain_db, float) / 10.0)
        thermal = DB_PER_NEPER_POWER * np.sqrt((1.0 + 2.0 * snr) / self.n_samples) / snr
        return np.sqrt(thermal**2 + self.extra_sigma_db**2)
