"""`adcs report DIR`: one self-contained HTML page (plots embedded, no server, no external
asset) for a mission folder (`adcs mission`, `adcs pil`) or a Monte Carlo folder
(`adcs montecarlo`); the sections are listed in ground/report.py."""
import os

NAME = "report"
HELP = "one self-contained HTML page (plots embedded) for a mission or Monte Carlo output folder"


def add_arguments(p):
    p.add_argument("dir", metavar="DIR", help="an `adcs mission` or `adcs montecarlo` output folder")
    p.add_argument("--out", default=None, help="HTML file to write (default DIR/report.html)")


def check(args):
    from ground import report as R
    from ground import validate as V

    try:
        kind = R.folder_kind(args.dir)
    except R.ReportError as e:
        raise V.UsageError("%s (command line DIR)" % e) from None
    if args.out is not None:
        parent = os.path.dirname(os.path.abspath(args.out))
        if os.path.isdir(args.out) or not os.path.isdir(parent):
            raise V.UsageError("--out %s: must be a file path in an existing folder (command line)" % args.out)
    return kind


def run(args):
    kind = check(args)
    from ground import report as R
    from ground import validate as V

    try:
        path = R.write_report(args.dir, args.out)
    except R.ReportError as e:
        raise V.UsageError(str(e)) from None
    print("%s report: %s" % (kind, os.path.abspath(path)))
    return 0
