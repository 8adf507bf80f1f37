"""The command-line convention of every ``python -m`` entry point of this library.

- A user's mistake (a bad option, a missing or corrupted file, an unknown
  scenario key, a wrong checkpoint) prints **one line** ``error: ...`` on stderr
  and exits with status 2; ``--debug`` shows the traceback instead.
- ``--help`` shows every option's default.
- Progress bars are on by default; ``--no-progress`` turns them off.
- Outputs go under ``--out``.

Usage in a command module::

    def build_parser() -> ArgumentParser:
        p = ArgumentParser("python -m pkg.cmd", __doc__)
        p.add_argument("--out", default="runs/cmd", help="output folder")
        add_progress(p)
        return p

    def run(argv=None) -> dict:                 # the work, for programs and tests
        args = build_parser().parse_args(argv)
        ...

    def main(argv=None) -> int:                 # the command
        return run_command(run, argv)
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, Callable, Sequence

from .errors import VsadynError

__all__ = ["ArgumentParser", "UsageError", "add_progress", "run_command", "USER_ERRORS"]


class UsageError(VsadynError, ValueError):
    """A command-line argument that cannot be used (raised by `ArgumentParser.error`)."""


#: exception types that are a user's mistake (one line, exit 2); anything else is a bug (traceback)
USER_ERRORS: tuple[type[BaseException], ...] = (VsadynError, OSError)


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Keeps the description's layout and appends every option's default."""


class ArgumentParser(argparse.ArgumentParser):
    """`argparse.ArgumentParser` with the library's convention.

    Its ``error`` raises `UsageError` (so `run_command` prints one line and
    exits 2), its help shows defaults, and it has a ``--debug`` flag.
    """

    def __init__(self, prog: str, description: str | None = None, **kwargs: Any) -> None:
        doc = (description or "").strip()
        first, _, rest = doc.partition("\n\n")
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(prog=prog, description=first or None, epilog=rest or None, **kwargs)
        self.add_argument("--debug", action="store_true", help="show a traceback on errors")

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


def add_progress(parser: argparse.ArgumentParser) -> None:
    """Add ``--no-progress`` (progress bars are shown by default)."""
    parser.add_argument("--no-progress", dest="progress", action="store_false",
                        help="turn the progress bars off (progress bars without this flag: %(default)s)")


def _wants_debug(argv: Sequence[str] | None) -> bool:
    args = sys.argv[1:] if argv is None else list(argv)
    return "--debug" in args


def run_command(body: Callable[[Sequence[str] | None], Any], argv: Sequence[str] | None = None) -> int:
    """Run a command's ``body(argv)`` under the convention; returns the exit status.

    ``body`` parses ``argv`` with an `ArgumentParser` and does the work. A
    `USER_ERRORS` exception prints ``error: <message>`` (one line) and returns
    2, unless ``--debug`` is among the arguments; ``--help`` returns 0.
    """
    try:
        out = body(argv)
    except SystemExit as exc:  # --help, --version
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 2)
    except USER_ERRORS as exc:
        if _wants_debug(argv):
            raise
        msg = " ".join(str(exc).split()) or type(exc).__name__
        print(f"error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    return out if isinstance(out, int) and not isinstance(out, bool) else 0
