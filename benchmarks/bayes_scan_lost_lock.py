"""Does the wide scan lose lock more often? ``bayes_scan`` (0.2 rad per step) at 3x and at 1x the CRB pair's
radius on the first 100 validation episodes, one batch of 100, the same episodes for both (issue 19):

    PYTHONPATH=benchmarks python benchmarks/bayes_scan_lost_lock.py

An episode "lost lock" where its RMSE exceeds 0.5 deg (a lost episode measures 7-8 deg; a locked one 0.07-0.12).
"""

import time

import bayes_powers_2d as b
import numpy as np

if __name__ == "__main__":
    p = b._bayes_params()
    scores = {}
    for radius in (3.0, 1.0):
        t = time.time()
        r = scores[radius] = b.score_scan({**p, b.ROTATION_KEY: 11.459, b.RADIUS_KEY: radius}, 100, "validation")
        lost = np.where(r > 0.5)[0]
        print(f"radius {radius}: mean {r.mean():.4f} median {np.median(r):.4f} lost {len(lost)} {lost.tolist()} "
              f"({time.time() - t:.0f} s)", flush=True)
    d = scores[3.0] - scores[1.0]
    print(f"3x - 1x: {d.mean():+.4f} +- {d.std(ddof=1) / np.sqrt(d.size):.4f} deg paired, lower on {(d < 0).sum()} "
          f"of {d.size}")
