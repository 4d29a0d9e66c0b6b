"""The `adcs` command line.

Each subcommand lives in its own module `ground/cmd_<name>.py`, which defines

    NAME = "mission"                 # the subcommand (dashes allowed)
    HELP = "one line for --help"
    def add_arguments(parser): ...   # argparse options
    def run(args) -> int: ...        # exit status

and is found here automatically, so adding a command never edits this file.
A command checks its input first with ``ground/validate.py`` and raises
``validate.UsageError`` before it creates anything; main() prints that one line as
``adcs COMMAND: ...`` and exits 2.  The shared option vocabulary is stated there.
"""
import argparse
import importlib
import pkgutil
import sys

import ground


def _commands():
    mods = []
    for info in pkgutil.iter_modules(ground.__path__):
        if info.name.startswith("cmd_"):
            mods.append(importlib.import_module("ground." + info.name))
    return sorted(mods, key=lambda m: m.NAME)


def build_parser():
    parser = argparse.ArgumentParser(prog="adcs", description="PyCubed ADCS ground tools")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in _commands():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv=None):
    from ground.validate import UsageError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except UsageError as e:            # bad input, found before anything was written (ground/validate.py)
        print("adcs %s: %s" % (args.command, e), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
