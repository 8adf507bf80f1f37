"""Figures of simulated data (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..recording import Recording

__all__ = ["plot_recording", "pick_stretch"]


def pick_stretch(rec: Recording, length: float = 8.0) -> tuple[int, int]:
    """Sample range ``[start, stop)`` of about ``length`` seconds, starting 1 s before the first event if any."""
    n = rec.n_samples
    w = min(n, int(round(length * rec.fs)))
    start = 0
    if rec.label is not None and rec.label.any():
        start = max(0, int(np.argmax(rec.label > 0)) - int(rec.fs))
    start = min(start, n - w)
    return start, start + w


def plot_recording(rec: Recording, path: str | Path, start: int | None = None, stop: int | None = None,
                   title: str | None = None) -> Path:
    """Write a PNG of joint torque, joint velocity, stiffness level and collision label over a stretch.

    Parameters
    ----------
    rec : Recording
    path : path
        PNG file to write (parent folders are created).
    start, stop : int, optional
        Sample range; by default `pick_stretch`.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if start is None or stop is None:
        start, stop = pick_stretch(rec)
    sl = slice(start, stop)
    t = rec.t[sl]
    fig, ax = plt.subplots(4, 1, figsize=(10, 8), sharex=True, constrained_layout=True)
    lab = rec.label[sl] if rec.label is not None else np.zeros(t.size)
    for a in ax:
        a.fill_between(t, 0, 1, where=lab > 0, transform=a.get_xaxis_transform(), color="tab:red", alpha=0.15,
                       lw=0)
    for j, c in enumerate(("tab:blue", "tab:orange")):
        ax[0].plot(t, rec.tau_J[sl, j], color=c, lw=0.8, label=f"tau_J joint {j + 1} (measured)")
        if rec.tau_ext is not None:
            ax[0].plot(t, rec.tau_ext[sl, j], color=c, lw=0.8, ls="--", label=f"tau_ext joint {j + 1} (true)")
        ax[1].plot(t, rec.dq[sl, j], color=c, lw=0.8, label=f"dq joint {j + 1} (estimate)")
        ax[2].step(t, rec.stiffness_level[sl, j], color=c, where="post", label=f"level joint {j + 1}")
    ax[0].set_ylabel("torque [N m]")
    ax[1].set_ylabel("velocity [rad/s]")
    ax[2].set_ylabel("stiffness level")
    ax[2].set_ylim(0.5, 4.5)
    ax[2].set_yticks([1, 2, 3, 4])
    ax[3].plot(t, lab, color="tab:red", lw=1.0, label="label (limit switch)")
    if rec.contact_force is not None:
        ax3b = ax[3].twinx()
        ax3b.plot(t, rec.contact_force[sl], color="k", lw=0.8, label="contact force [N]")
        ax3b.set_ylabel("force [N]")
    ax[3].set_ylabel("label")
    ax[3].set_xlabel("time [s]")
    for a in ax[:3]:
        a.legend(loc="upper right", fontsize=7, ncol=2)
    ax[3].legend(loc="upper left", fontsize=7)
    fig.suptitle(title or f"{rec.meta.get('name', 'recording')} (shaded: collision label)")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
