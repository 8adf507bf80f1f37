"""
The safety loop on one impact
=============================

Detection delay matters because of what the robot does next. Here one impact of the paper's point-to-point
motion (`vsadyn.sim.sample_impacts`) meets the hand of ISO/TS 15066 (`vsadyn.sim.body_region`), clamped
against a wall, at stiffness level 4. A momentum observer detector runs *in the loop*: its stream is stepped
on every sample, its alarm (the evaluation's causal filter and alarm, `vsadyn.metrics.AlarmFilter`) starts a
reaction (`vsadyn.sim.REACTIONS`) after the actuation latency, and the body's force follows from the robot's
motion and the body's impedance. The study behind it is ``python -m studies.safety``.
"""

import matplotlib.pyplot as plt
import numpy as np

from observers import MomentumObserverDetector
from vsadyn.sim import ImpactSimulator, body_region, nominal_arm, sample_impacts

# short impacts: 0.3 s of approach, 0.6 s after the contact instant
safety = {"impact": {"approach": 0.3, "after": 0.6, "motion": 6.0}}
config = {"sim": {"warmup": 0.2}}
impacts = sample_impacts(seed=5, n=1, config=config, safety=safety)
print(impacts[0].describe())

# the detector is fitted on the same motion without a body (collision-free)
free = ImpactSimulator(impacts, 4, None, config=config, safety=safety)
det = MomentumObserverDetector(nominal_arm(), threshold="constant").fit(free.recordings(free.run()))

hand = body_region("hand", "clamped")
sim = ImpactSimulator(impacts, 4, hand, config=config, safety=safety)
runs = {reaction: sim.run(reactions=reaction, streams=[det.stream()]) for reaction in ("none", "stop", "soften")}
t = (np.arange(sim.N) - sim.n_w) / sim.fs  # [s] from the end of the warm-up
for reaction, run in runs.items():
    start, alarm = int(run.contact_start[0]), int(run.alarm[0])
    delay = "no alarm" if alarm < 0 else f"alarm {1e3 * (alarm - start) / sim.fs:.0f} ms after the contact"
    k = int(np.argmax(run.force_peak[:, 0]))
    print(f"{reaction:>7s}: {delay}, peak force {run.force_peak[k, 0]:6.1f} N at {1e3 * (k - start) / sim.fs:.0f} ms "
          f"(permissible {hand.permissible_N:.0f} N), {run.force[-1, 0]:6.1f} N at the end")

# %%
# The force on the hand under each reaction; the dotted line is the permissible force of a clamped contact.
# The first peak comes in the impact's first milliseconds, before the alarm plus the actuation latency: no
# reaction reaches it. After it, without a reaction the controller keeps pushing the hand against the wall;
# ``stop`` releases it and ``soften`` (level 1, with the DVSA's switching transient) lowers the force.
fig, ax = plt.subplots(figsize=(8, 3.5))
for reaction, run in runs.items():
    ax.plot(t, run.force[:, 0], lw=1.0, label=reaction)
ax.axhline(hand.permissible_N, color="k", ls=":", lw=0.8, label="permissible (clamped)")
start = (int(runs["none"].contact_start[0]) - sim.n_w) / sim.fs
ax.set(xlabel="t [s]", ylabel="force on the hand [N]", xlim=(start - 0.05, t[-1]))
ax.legend(fontsize=8)
fig.tight_layout()
