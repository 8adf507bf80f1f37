"""
Identification, step by step
============================

Model-based detectors are only as good as their model, and the model comes from the robot's own
collision-free data. This example identifies the simulated two-link DVSA arm the way a lab would, at a small
scale: the simulator's shipped excitation (an optimised periodic Fourier trajectory), offline signal processing,
the base parameters of the link dynamics, the motor side (rotor inertia, spring stiffness, friction), and a
check on held-out motion. The notebook *Identification of the DVSA arm* goes through the same steps at length.
"""

import matplotlib.pyplot as plt
import numpy as np

from identification import FilterSpec, base_parameters, identify, process_recording
from vsadyn.sim import default_config, merge_config, nominal_arm, protocol_scenarios, simulate, true_arm

cfg = merge_config(default_config(), {"sim": {"n_workers": 1}})
nominal = nominal_arm(cfg)  # the CAD model: what the robot's maker gives; the starting point
scenarios = protocol_scenarios("paper", seed=0, scale=0.05, config=cfg, splits=["excitation", "excitation_val"])
recordings = simulate(scenarios, config=cfg, n_workers=1)
train = [r for r in recordings if r.meta["split"] == "excitation"]
val = [r for r in recordings if r.meta["split"] == "excitation_val"]
print(f"excitation: {sum(r.duration for r in train):.1f} s, validation: {sum(r.duration for r in val):.1f} s")

# %%
# Base parameters
# ---------------
# The joint torque is linear in the inertial parameters, ``tau = Y(q, q', q'') beta``; only some combinations
# (the base parameters) are identifiable from joint data.
bp = base_parameters(nominal)
print(f"{bp.n_base} base parameters: {bp.names}")

# %%
# Offline signal processing
# -------------------------
# Offline, a zero-phase low-pass filter and numerical derivatives are allowed (the detectors, online, are
# causal). The acceleration and the spring's deflection ``theta - q`` of the first excitation recording:
spec = FilterSpec()
sig = process_recording(train[0], spec)
fig, ax = plt.subplots(1, 2, figsize=(9, 3))
ax[0].plot(sig.t, sig.ddq, lw=0.7)
ax[0].set(xlabel="t [s]", ylabel="q'' [rad/s²]", title=f"zero-phase, {spec.cutoff:g} Hz")
ax[1].plot(sig.t, 1e3 * sig.deflection, lw=0.7)
ax[1].set(xlabel="t [s]", ylabel="theta - q [mrad]", title="spring deflection")
fig.tight_layout()

# %%
# Identify and validate
# ---------------------
# `identification.identify` fits the link dynamics by weighted least squares and each joint's motor side
# (rotor inertia ``B``, stiffness ``K``, Coulomb + viscous + Stribeck friction); its ``model`` is an
# `vsadyn.ArmModel`, what every observer takes. The held-out torque error is compared with the sensor's noise.
res = identify(train, nominal, method="wls")
for j, f in enumerate(res.motor_fits):
    print(f"joint {j}: K = {f.params['K']:.2f} N m/rad (nominal {nominal.stiffness_table[j, 3]:.1f}), "
          f"B = {f.params['B']:.4f} kg m²")
true = true_arm(cfg)  # the simulator's truth: only to score the result, never given to identification
metrics = res.validate(val, true_model=true, noise_floor=np.asarray(cfg["sensors"]["tau_J_noise"]))
print("held-out RMSE over the noise floor per joint:", np.round(metrics["tau_J"]["rmse_over_noise"], 2).tolist())
print(f"median parameter error: identified {100 * metrics['parameter_errors']['median_identified']:.2f} %, "
      f"nominal {100 * metrics['parameter_errors']['median_nominal']:.2f} %")

# %%
# The identified model's joint torque on the held-out recording, beside the measured one.
vsig = process_recording(val[0], spec)
pred = res.predict_joint_torque(vsig)
fig, ax = plt.subplots(2, 1, figsize=(9, 4), sharex=True)
for j in range(2):
    ax[j].plot(vsig.t, val[0].tau_J[vsig.index, j], lw=0.5, color="0.6", label="measured tau_J")
    ax[j].plot(vsig.t, pred[:, j], lw=1.0, label="identified model")
    ax[j].set_ylabel(f"tau_J{j + 1} [N m]")
ax[0].legend(fontsize=8)
ax[1].set_xlabel("t [s]")
fig.tight_layout()
