"""Moved to `vsadyn.metrics.tradeoff` (trade-off curves); this module forwards to it for one release.

Import from `vsadyn.metrics.tradeoff` instead.
"""

import importlib as _importlib

_target = _importlib.import_module("vsadyn.metrics.tradeoff")
__all__ = list(_target.__all__)


def __getattr__(name: str):
    return getattr(_target, name)
