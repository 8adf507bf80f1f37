"""vsadyn.io: loaders of real robot recordings into `vsadyn.Recording` objects.

- `load_doosan`, `split_doosan`, `load_doosan_split`: the real collision stream of a
  6-DoF Doosan collaborative arm (100 Hz, motor-current torque, labelled collisions).
- `read_table`, `write_table`, `default_columns`: any robot's log as a CSV or Parquet
  table (one row per sample, a column mapping to the `Recording` fields), and back
  (`vsadyn.io.tabular`).
- `load_madcnn_file`, `madcnn_protocol`: the MAD-CNN authors' DVSA recordings
  (``signal/*.mat``, variable ``Expri_Data``, 1 kHz) and their mapping to the
  paper's splits and stiffness levels (`vsadyn.io.madcnn`).

Loaders never import the simulator. The Doosan loader uses numpy and the standard
library only, the ``.mat`` loader scipy; the tabular reader and writer import pandas (and pyarrow for Parquet)
when called, an optional extra: ``pip install 'vsa-collision[io]'``.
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
from .madcnn import (
    MADCNN_FILES,
    MADCNN_FS,
    MADCNN_OPTIONAL_FILES,
    MADCNN_SPLITS,
    MADCNN_VARIABLE,
    MadcnnData,
    load_madcnn_file,
    madcnn_protocol,
    parse_madcnn_name,
)
from .tabular import default_columns, read_table, write_table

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
    "read_table",
    "write_table",
    "default_columns",
    "MADCNN_FILES",
    "MADCNN_FS",
    "MADCNN_OPTIONAL_FILES",
    "MADCNN_SPLITS",
    "MADCNN_VARIABLE",
    "MadcnnData",
    "load_madcnn_file",
    "madcnn_protocol",
    "parse_madcnn_name",
]
