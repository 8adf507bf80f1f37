"""
Your own detector: protocol, checks, evaluation, trade-off, comparison
======================================================================

A detector class of your own (`TorqueStep`, in ``mydetectors.py`` beside this example: the step of the joint
torque over a short lag, over a threshold tuned on collision-free motion) goes through every step a shipped
detector does: the conformance suite (`vsadyn.check_detector`), the common evaluation
(`vsadyn.metrics.evaluate_detector`), the trade-off curve through its ``decision_threshold``, and the comparison's
registry by name (``--methods mydetectors:TorqueStep``). Synthetic arrays stand in for a two-joint arm's log at
1 kHz: friction, sensor noise, and collisions whose torque rises over 40 ms to a random height.
"""

import inspect

import matplotlib.pyplot as plt
import numpy as np
from mydetectors import TorqueStep

from studies.methods import external_method
from vsadyn import Recording, check_detector
from vsadyn.metrics import evaluate_detector


def my_log(seconds, seed, hits=()):
    """Two joints at 1 kHz: angles [deg], torques [N m], a collision starting in each 250 ms slot of `hits`."""
    rng, t = np.random.default_rng(seed), np.arange(int(seconds * 1000)) / 1000.0
    q = np.c_[40 * np.sin(t), 30 * np.sin(1.3 * t)]  # deg
    v = np.c_[40 * np.cos(t), 39 * np.cos(1.3 * t)]  # deg/s
    slot = np.floor(t * 4)
    hit = np.isin(slot, hits)
    height = rng.uniform(0.2, 1.2, size=int(slot.max()) + 1)[slot.astype(int)]  # each collision's torque [N m]
    rise = np.clip((t - slot / 4) / 0.04, 0.0, 1.0)  # rising over 40 ms from the slot's start
    tau = 0.3 * np.tanh(v / 2) + 0.004 * v + 0.03 * rng.standard_normal(q.shape) + (hit * height * rise)[:, None]
    return Recording.from_arrays(q, t=t, tau_J=tau, label=hit if len(hits) else None, units="deg")


free_motion = [my_log(60, seed=0)]
recordings = [my_log(60, seed=1, hits=range(8, 240, 12)), my_log(60, seed=2)]
print(f"{recordings[0].n_events} collisions in one minute, then a minute of free motion")

# %%
# The class
# ---------
# Its parameters in ``__init__``, learned attributes ending in ``_``, ``score`` per sample (``predict`` is
# ``score > decision_threshold``), a causal ``stream`` whose ``step`` gives the same decisions.
print(inspect.getsource(TorqueStep))

# %%
# The conformance suite
# ---------------------
# `vsadyn.check_detector` takes the unfitted detector and raises `vsadyn.ConformanceError` on a failure.
print(check_detector(TorqueStep(), free_motion, [r.slice(0, 5000) for r in recordings]))

# %%
# The evaluation on your recordings
# ---------------------------------
# One row per causal filter length: the collision events, the detection failures (DFn), the mean detection
# delay and the false alarms per hour of free motion; the operating point is the shortest filter within the
# false-alarm budget.
det = TorqueStep().fit(free_motion)
ev = evaluate_detector(det, {"mine": recordings}, name="TorqueStep", cf_ms=(0.0, 5.0, 10.0), modes=("causal",))
cols = ("cf_ms", "events", "DFn", "DD_mean_ms", "FA_per_hour_free")
print("".join(f"{c:>18s}" for c in cols))
for row in ev.rows:
    print("".join(f"{row[c]:>18.4g}" if isinstance(row[c], float) else f"{row[c]!s:>18s}" for c in cols))
print("operating point:", {k: ev.operating_point[k] for k in ("cf_ms", "DFn", "DD_mean_ms")})

# %%
# The trade-off curve
# -------------------
# The evaluation scales ``decision_threshold`` 0.5-3 times at the operating filter: a lower threshold detects
# more, and earlier, and pays in false alarms; too low, and an alarm raised by noise still holds when a
# collision starts, so the detected share falls again.
curve = ev.curve
share = [p["detected"] / p["events"] for p in curve]
fa = [p["FA_per_hour_free"] for p in curve]
fig, ax = plt.subplots(figsize=(6, 3.5))
ax.plot(fa, share, "o-")
for p, x, y in zip(curve, fa, share):
    ax.annotate(f"x{p['scale']:g}", (x, y), textcoords="offset points", xytext=(4, -10), fontsize=8)
ax.set(xlabel="false alarms per hour of free motion", ylabel="detected share",
       title="TorqueStep: its threshold scaled around the tuned one")
fig.tight_layout()

# %%
# In the comparison, by name
# --------------------------
# `studies.methods.external_method` is what ``python -m studies.compare --methods mydetectors:TorqueStep``
# resolves the name with (this example's folder is on the path, as your working folder is): the family, the
# training data and the note the reports show.
entry = external_method("mydetectors:TorqueStep")
print(entry.name, entry.kind, entry.train, entry.note, sep=" | ")
print("PYTHONPATH=docs/examples python -m studies.compare --quick --out runs/mine "
      "--methods MOB-const Never mydetectors:TorqueStep")
