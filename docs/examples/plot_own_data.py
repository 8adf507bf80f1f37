"""
Your own data: from arrays to a table
=====================================

Any robot's log becomes a `vsadyn.Recording` with `vsadyn.Recording.from_arrays`: plain arrays of shape
(N, joints) and a time axis. Here synthetic arrays stand in for a two-joint arm's log at 1 kHz (friction,
sensor noise, and collisions that add 1 N m on both joints). A model-free detector is fitted on a
collision-free minute and scored on a minute with collisions and a minute without, by the evaluation every
study uses (`vsadyn.metrics.evaluate_detector`).
"""

import matplotlib.pyplot as plt
import numpy as np

from observers import AdaptiveResidualDetector
from vsadyn import Recording
from vsadyn.metrics import evaluate_detector


def my_log(seconds, seed, hits=()):
    """Two joints at 1 kHz: angles [deg], torques [N m], a collision in each 250 ms slot listed in `hits`."""
    rng, t = np.random.default_rng(seed), np.arange(int(seconds * 1000)) / 1000.0
    q = np.c_[40 * np.sin(t), 30 * np.sin(1.3 * t)]  # deg
    v = np.c_[40 * np.cos(t), 39 * np.cos(1.3 * t)]  # deg/s
    hit = np.isin(np.floor(t * 4), hits)
    tau = 0.3 * np.tanh(v / 2) + 0.004 * v + 0.03 * rng.standard_normal(q.shape) + 1.0 * hit[:, None]
    return Recording.from_arrays(q, t=t, tau_J=tau, label=hit if len(hits) else None, units="deg")


train = [my_log(60, seed=0)]
test = [my_log(60, seed=1, hits=range(8, 240, 12)), my_log(60, seed=2)]
print(f"{test[0].n_samples} samples at {test[0].fs:g} Hz, {test[0].n_events} collisions")

# %%
# Fit and evaluate
# ----------------
# The compensation of offset and friction and the threshold are fitted on the collision-free minute; the
# rows are one per causal filter length ``cf_ms``.
det = AdaptiveResidualDetector(source="tau_J", threshold="constant").fit(train)
ev = evaluate_detector(det, {"real": test}, name="Adaptive", cf_ms=(0.0, 2.0, 5.0, 10.0), modes=("causal",))
cols = ("cf_ms", "events", "DFn", "DD_mean_ms", "FA_per_hour_free")
print("".join(f"{c:>18s}" for c in cols))
for row in ev.rows:
    print("".join(f"{row[c]:>18.4g}" if isinstance(row[c], float) else f"{row[c]!s:>18s}" for c in cols))
print("operating point:", {k: ev.operating_point[k] for k in ("cf_ms", "DFn", "DD_mean_ms")})

# %%
# The score and the decisions
# ---------------------------
# The detector's score (its residual over the threshold's scale) and its raw decisions on the first
# seconds of the collision minute, beside the label.
rec = test[0].slice(0, 8000)
score, alarm = det.score(rec), det.predict(rec)
fig, ax = plt.subplots(2, 1, figsize=(8, 4), sharex=True)
ax[0].plot(rec.t, rec.tau_J, lw=0.5)
ax[0].set_ylabel("tau_J [N m]")
ax[1].plot(rec.t, score, lw=0.6, label="score")
ax[1].axhline(det.decision_threshold, color="k", ls=":", label="threshold")
ax[1].fill_between(rec.t, 0, rec.label * np.max(score), color="C1", alpha=0.2, lw=0, label="collision")
ax[1].set(xlabel="t [s]", ylabel="score")
ax[1].legend(fontsize=8, loc="upper right")
fig.tight_layout()
