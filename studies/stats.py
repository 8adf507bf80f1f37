"""Moved to `vsadyn.metrics.stats` (intervals and paired differences); this module forwards to it for one release.

Import from `vsadyn.metrics.stats` instead.
"""

import importlib as _importlib

_target = _importlib.import_module("vsadyn.metrics.stats")
__all__ = list(_target.__all__)


def __getattr__(name: str):
    return getattr(_target, name)
