"""Shared test data: a synthetic stream that did not come from the simulator, and one folder of simulated datasets."""

from __future__ import annotations

import os

import numpy as np
import pytest

from vsadyn import Recording


def doosan_like_stream(n: int = 6000, nj: int = 6, seed: int = 0, events=((2500, 2560), (4200, 4230)),
                       fs: float = 100.0) -> Recording:
    """A synthetic stream of a robot that logs its own model torque, at 100 Hz.

    ``tau_m = 0.5 tau_dyn + 0.3 tanh(dq / 0.02) + 0.4 dq + noise``, plus 0.8 on joint 1 during each event.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    phase = rng.uniform(0, 2 * np.pi, nj)
    q = 0.5 * np.sin(0.7 * t[:, None] + phase)
    dq = 0.35 * np.cos(0.7 * t[:, None] + phase)
    tau_dyn = 3.0 * np.sin(q) + 0.2 * dq
    tau_m = 0.5 * tau_dyn + 0.3 * np.tanh(dq / 0.02) + 0.4 * dq + 0.01 * rng.normal(size=(n, nj))
    label = np.zeros(n, np.int8)
    for a, b in events:
        label[a:b] = 1
        tau_m[a:b, 1] += 0.8
    return Recording(t=t, q=q, dq=dq, tau_m=tau_m, q_ref=q, dq_ref=dq, label=label, extras={"tau_dyn": tau_dyn},
                     meta={"name": f"doosan-like-{seed}", "split": "train"}, fs=fs)


class ReplayStream:
    """A detector stream that replays given raw decisions, one per recorded sample."""

    def __init__(self, decision: np.ndarray) -> None:
        self.decision, self.k = decision, 0

    def step(self, sample) -> bool:
        self.k += 1
        return bool(self.decision[self.k - 1])


@pytest.fixture(scope="session")
def replay():
    """`ReplayStream`, the class (call it with one run's decisions, shape (N,)) for the safety loop's streams."""
    return ReplayStream


@pytest.fixture(scope="session")
def doosan_like():
    """`doosan_like_stream`, the generator (call it with the size, joints, seed and events wanted)."""
    return doosan_like_stream


@pytest.fixture(scope="session")
def sim_data(tmp_path_factory):
    """One folder of simulated datasets for the whole test run, shared by the xdist workers.

    Studies cache their datasets in folders named by content (`vsadyn.sim.generate_dataset`), and a process
    that asks for a folder another is writing waits for it (`vsadyn.fileio.folder_lock`): the tests that run
    a study on the same quick data simulate it once. A test that looks at the folder's content uses its own.
    """
    base = tmp_path_factory.getbasetemp()
    root = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "sim-data"
    root.mkdir(parents=True, exist_ok=True)
    return root
