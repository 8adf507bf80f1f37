"""
A realistic-world effect and what it does to a residual
=======================================================

The default simulated world is *ideal*: its plant has exactly the structure identification fits, so a
momentum observer's residual on a good model is little but filtered noise. `vsadyn.sim.effects` adds what
real joints do and the models do not; each effect is switched on and scaled by ``effects.<name>.scale``
(`vsadyn.sim.with_effects`). Here one collision-free run of the same motion (same seed) is simulated in the
ideal world and in a world with a cable's torque on the links (``cable_torque``:
``-(k (q - r) + a sin(2 (q - r)) + H tanh(q' / v_h))``, a spring, a ripple and the cable's hysteresis) at its
default magnitude and at twice it, and one momentum observer detector, calibrated in the ideal world,
watches all three.
"""

import matplotlib.pyplot as plt
import numpy as np

from observers import MomentumObserverDetector
from vsadyn.sim import Scenario, default_config, merge_config, nominal_arm, simulate, with_effects

base = merge_config(default_config(), {"sim": {"n_workers": 1}})
worlds = {"ideal": base, "cable x1": with_effects(base, {"cable_torque": 1.0}),
          "cable x2": with_effects(base, {"cable_torque": 2.0})}


def free_run(cfg, seed, duration=5.0):
    """A collision-free run of random point-to-point motion at level 4."""
    sc = Scenario(f"free-{seed}", duration, seed, levels=(4, 4), collisions=[])
    return simulate([sc], config=cfg, n_workers=1)[0]


# the detector is calibrated in the ideal world, on another motion (seed 1)
det = MomentumObserverDetector(nominal_arm(base), threshold="constant").fit([free_run(base, seed=1)])
runs = {name: free_run(cfg, seed=2) for name, cfg in worlds.items()}
for name, rec in runs.items():
    r = det.residual(rec)
    rms = np.sqrt(np.mean(r[rec.t > 1.0] ** 2, axis=0))
    print(f"{name:>15s}: residual RMS {np.round(rms, 4).tolist()} N m, "
          f"{100 * np.mean(det.predict(rec)):.1f} % of the samples over the threshold")

# %%
# The residual of joint 1 (the observer's estimate of an external torque that is not there) and the
# constant threshold tuned in the ideal world. The cable's torque acts on the links, so the link-side observer
# cannot tell it from an external torque: the residual grows with the effect's magnitude and crosses the
# threshold the ideal world gave it (`observers.AdaptiveResidualDetector` follows such slow model errors).
fig, ax = plt.subplots(len(runs), 1, figsize=(8, 6), sharex=True, sharey=True)
for a, (name, rec) in zip(ax, runs.items()):
    r, th = det.residual(rec), det.thresholds(rec)
    a.plot(rec.t, r[:, 0], lw=0.5)
    a.plot(rec.t, th[:, 0], "k:", lw=0.8)
    a.plot(rec.t, -th[:, 0], "k:", lw=0.8)
    a.set_ylabel(f"{name}\nr1 [N m]")
ax[-1].set_xlabel("t [s]")
fig.tight_layout()
