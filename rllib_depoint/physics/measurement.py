"""Probe power measurements with SNR-characterised thermal noise.

Each probe receives r_k = a e^{j phi} + n_k, n_k ~ CN(0, N0), k = 1..K, with |a|^2 = SNR_peak * G (G the
linear AUT gain towards the probe, 1 on boresight).  It reports the noise-subtracted power estimate
P = mean_k |r_k|^2 - N0, normalised to the noiseless boresight power and expressed in dB.  Far off the beam
|a|^2 is small, the estimate is dominated by noise (the paper's "low EIRP" effect), and it is floored so a
dB value is never NaN or -inf.  Sampling uses the exact distribution: 2 sum_k |r_k|^2 / N0 is noncentral
chi-square with 2K degrees of freedom and noncentrality 2K |a|^2 / N0.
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

    def measure_db(self, gain_db: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy power (dB relative to noiseless boresight) for true gains ``gain_db``."""
        snr = self.peak_snr * 10.0 ** (np.asarray(gain_db, float) / 10.0)
        k = self.n_samples
        total = rng.noncentral_chisquare(2 * k, 2 * k * snr) / (2 * k)  # mean |r|^2 in units of N0
        floor = 10.0 ** (self.floor_db / 10.0)
        power = np.maximum(total - 1.0, floor) / self.peak_snr
        out = 10.0 * np.log10(power)
        if self.extra_sigma_db > 0:
            out = out + rng.normal(0.0, self.extra_sigma_db, size=out.shape)
        return out

    def sigma_db(self, gain_db: np.ndarray) -> np.ndarray:
        """Standard deviation (dB) of a measurement at ``gain_db``, first-order (delta method).

        Var(P) = (1 + 2 SNR) / K in units of N0^2, so sigma_dB = 4.343 sqrt((1 + 2 SNR) / K) / SNR.
        """
        snr = self.peak_snr * 10.0 ** (np.asarray(gain_db, float) / 10.0)
        thermal = DB_PER_NEPER_POWER * np.sqrt((1.0 + 2.0 * snr) / self.n_samples) / snr
        return np.sqrt(thermal**2 + self.extra_sigma_db**2)
