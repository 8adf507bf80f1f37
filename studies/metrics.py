"""Moved to `vsadyn.metrics` (the library's public evaluation); this module forwards to it for one release.

Import from `vsadyn.metrics` instead.
"""

import importlib as _importlib

_target = _importlib.import_module("vsadyn.metrics")
__all__ = list(_target.__all__)


def __getattr__(name: str):
    return getattr(_target, name)
