"""The ``supercav`` command: a table of commands, each a module with ``HELP``, ``setup(parser)``
and ``run(args) -> exit status``; every command's work runs under the one supervisor
(:mod:`supercav.cli.supervisor`). Adding a command: one module and one row of COMMANDS.

Angles are entered and printed in degrees, labelled as such; everything else is SI. Bad input
gives one line on stderr, ``supercav: error: <field> ... <allowed range>``, exit status 2, and no
file. Exit status: 0 ok, 1 not optimal / missed / failed, 2 bad input, 128 + n after signal n
(130 SIGINT, 143 SIGTERM).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

from .common import PROG, CliError, Parser, json_safe
from .supervisor import RUN, guarded, install_handlers, restore_handlers

__all__ = ["main", "build_parser", "CliError", "COMMANDS"]

#: (name, module under supercav.cli)
COMMANDS = (("trim", "trim"), ("simulate", "simulate"), ("dive", "dive"), ("plan", "plan"),
            ("sweep", "sweep"), ("guide", "guide"))

_json_safe = json_safe  # older callers


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("supercav")
    except metadata.PackageNotFoundError:  # pragma: no cover - a source tree without install
        return "unknown"


def build_parser() -> Parser:
    parser = Parser(prog=PROG, description="Optimal manoeuvres of supercavitating vehicles.")
    parser.add_argument("--version", action="version", version=f"{PROG} {_version()}")
    sub = parser.add_subparsers(dest="command", title="commands", parser_class=Parser)
    for name, module in COMMANDS:
        mod = importlib.import_module(f"{__name__}.{module}")
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.setup(p)
        p.set_defaults(func=mod.run)
    return parser


def _hint(message: str, argv: list[str]) -> str:
    """argparse's "expected one argument" for a negative value: say how to write it."""
    if "expected one argument" in message:
        return (f"{message} (a value that starts with '-' is written OPTION=VALUE, e.g. "
                "--nodes=-5,20)")
    return message


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``supercav`` command; return the exit status (see the module docstring)."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    handlers = install_handlers()
    RUN["argv"] = args_list

    def work() -> int:
        parser = build_parser()
        try:
            args = parser.parse_args(args_list)
        except CliError as exc:
            raise CliError(_hint(str(exc), args_list)) from None
        except SystemExit as exc:  # --help, --version
            return int(exc.code or 0)
        if getattr(args, "func", None) is None:
            parser.print_help()
            return 0
        return int(args.func(args))

    _first_line(args_list)
    try:
        return guarded(work)
    finally:
        restore_handlers(handlers)


_LONG = ("dive", "plan", "guide", "sweep", "simulate")


def _first_line(argv: list[str]) -> None:
    """On a terminal, a long command says so at once (its progress line follows once the inputs
    are checked and the work starts); nothing with --json, --quiet, --check or --help."""
    if not argv or argv[0] not in _LONG or any(
            a in ("--json", "--quiet", "--check", "-h", "--help") for a in argv):
        return
    try:
        if sys.stderr.isatty():
            print(f"{PROG} {argv[0]}: checking the inputs", file=sys.stderr, flush=True)
    except (AttributeError, ValueError):
        pass
