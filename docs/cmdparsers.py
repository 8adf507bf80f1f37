"""Every command's parser for sphinx-argparse, its help strings escaped for reStructuredText (``*.json``)."""

from __future__ import annotations

import importlib
from argparse import ArgumentParser

COMMANDS = ["vsadyn.sim.generate", "vsadyn.sim.bench", "identification.fit", "observers.bench", "learned.train",
            "learned.bench", "studies.compare", "studies.evaluate", "studies.robustness", "studies.safety",
            "studies.learning", "studies.paper", "studies.real", "studies.realism", "studies.identification",
            "studies.payload", "studies.excitation", "studies.summary", "examples.panda"]


def parser(module: str) -> ArgumentParser:
    """``module.build_parser()`` with ``*`` escaped in every option's help.

    Parameters
    ----------
    module : str
        The command's module, e.g. ``"studies.compare"``.

    Returns
    -------
    argparse.ArgumentParser
    """
    p = importlib.import_module(module).build_parser()
    parsers = [p]
    while parsers:  # the parser and its subcommands' parsers
        for action in parsers.pop()._actions:
            if action.help:
                action.help = action.help.replace("*", r"\*")
            if isinstance(action.default, (list, tuple)):
                action.default = [d.replace("*", r"\*") if isinstance(d, str) else d for d in action.default]
            choices = getattr(action, "choices", None)
            if isinstance(choices, dict):  # a subcommand's parser
                parsers += [c for c in choices.values() if isinstance(c, ArgumentParser)]
    return p


def _command(module: str):
    return lambda: parser(module)


for _module in COMMANDS:
    globals()[_module.replace(".", "_")] = _command(_module)
