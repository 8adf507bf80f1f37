"""vsadyn.io: loaders of real robot recordings into `vsadyn.Recording` objects.

- `load_doosan`, `split_doosan`, `load_doosan_split`: the real collision stream of a
  6-DoF Doosan collaborative arm (100 Hz, motor-current torque, labelled collisions).

Loaders use numpy and the standard library only; they never import the simulator.
"""

from .doosan import (
    DOOSAN_FILE,
    DOOSAN_FS,
    DOOSAN_JOINTS,
    REQUIRED_COLUMNS,
    TRAIN_FRACTION,
    DRIVES_OFF_MIN_S,
    DoosanSplit,
    drives_off,
    load_doosan,
    load_doosan_split,
    split_doosan,
)

__all__ = [
    "DOOSAN_FILE",
    "DOOSAN_FS",
    "DOOSAN_JOINTS",
    "REQUIRED_COLUMNS",
    "TRAIN_FRACTION",
    "DRIVES_OFF_MIN_S",
    "DoosanSplit",
    "drives_off",
    "load_doosan",
    "load_doosan_split",
    "split_doosan",
]
