"""
Any robot: the Franka Panda
===========================

The identification and the observers need no part of the DVSA simulator. `examples.panda` loads the 7-DoF
Panda of ``example-robot-data`` (the finger joints locked), simulates it as a rigid arm (Pinocchio's ABA at
1 kHz, joint friction, a computed-torque controller on a sum-of-sines excitation, seeded noise on ``q`` and
``tau_J``), identifies its base parameters and per-joint Coulomb + viscous friction with
`identification.identify_rigid` from a nominal model whose inertias are the URDF's off by up to 30 %, then runs
`observers.MomentumObserver` on the identified model while a constant force pushes on the hand.

This is ``python -m examples.panda --quick`` (12 s of excitation instead of 30 s).
"""

import matplotlib.pyplot as plt

from examples.panda import format_table, run_example

summary, arrays = run_example(seed=0, quick=True)
print(format_table(summary))
print(f"the same observer on the nominal model: {100 * summary['ext_torque_rel_error_nominal_model']:.2f} %")
print(f"base parameters against the URDF's: identified {100 * summary['base_parameter_rel_error']:.2f} %, "
      f"nominal {100 * summary['nominal_base_parameter_rel_error']:.2f} %")

# %%
# The observer's estimate against the true external torque ``J(q)^T f`` per joint; the averaging window
# (from the force's start plus the observer's settling time to its end) is shaded.
t, r, te, w = arrays["t"], arrays["r"], arrays["tau_ext"], arrays["window"]
fig, axes = plt.subplots(r.shape[1], 1, figsize=(8, 9), sharex=True)
for j, ax in enumerate(axes):
    ax.plot(t, r[:, j], "C0", lw=0.6, label="momentum observer (identified model)")
    ax.plot(t, te[:, j], "k", lw=1.2, label="true J^T f")
    ax.axvspan(t[w][0], t[w][-1], color="C1", alpha=0.15, lw=0)
    ax.set_ylabel(f"joint {j + 1}\n[N m]")
axes[0].legend(loc="upper left", fontsize=8, ncol=2)
axes[-1].set_xlabel("t [s]")
fig.tight_layout()
