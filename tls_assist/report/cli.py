"""``tls-assist report``: the paper's result tables from CARLA leaderboard results files.

Register as a subcommand by calling :func:`main` with the arguments after ``report``::

    tls-assist report [--tiny FILE ...] [--short FILE ...] [--long FILE ...]
                      [--baseline-tiny FILE ...] [--baseline-short FILE ...] [--baseline-long FILE ...]
                      [--name NAME] [--baseline-name NAME]
                      [--format {markdown,csv,json} | --json | --csv | --markdown]
                      [--overall {routes,tracks}] [--per-km] [--per-route] [--decimals N] [-o FILE]

Inputs: ``--tiny``, ``--short``, ``--long`` each take one results JSON per repetition of that LangAuto track.
The baseline for the comparison columns is given the same way with ``--baseline-tiny``, ``--baseline-short``,
``--baseline-long`` (one flag per track, never mixed with the method's flags; a track without baseline files
has no comparison). Every track flag may be given more than once; the files add up.

Output (stdout, or ``--output FILE``): Markdown (default), ``--csv`` or ``--json``. Problems go to stderr,
one line each: ``PATH: error: ...`` (the file is skipped), ``PATH: warning: ...`` (the file is used) or
``PATH: note: ...``.

Exit status: 0 all files read; 1 a file was bad (or a baseline track had no readable file) but a report was
written; 2 usage error, or none of the method's files could be read (nothing is written then).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from typing import TextIO

from tls_assist.cli.outputs import refuse_overwriting
from tls_assist.errors import InputError
from tls_assist.report.results import Problem, ResultsFile, load_results
from tls_assist.report.tables import (
    OVERALL_MODES,
    TRACKS,
    consistency_warnings,
    render_csv,
    render_json,
    render_markdown,
    summarize,
)

PROG = "tls-assist report"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Recompute DS, RC, IS, infraction counts and route statuses from leaderboard results JSON "
                    "files (one per repetition) and print the paper's tables.",
    )
    files = parser.add_argument_group("results files (one per repetition)")
    for track in TRACKS:
        files.add_argument(f"--{track}", nargs="+", action="extend", default=[], metavar="FILE",
                           help=f"results of the {track.capitalize()} track")
    for track in TRACKS:
        files.add_argument(f"--baseline-{track}", nargs="+", action="extend", default=[], metavar="FILE",
                           dest=f"baseline_{track}", help=f"baseline results of the {track.capitalize()} track")
    parser.add_argument("--name", default="method", help="row label of the method (default: %(default)s)")
    parser.add_argument("--baseline-name", default="baseline", help="row label of the baseline (default: %(default)s)")
    fmt = parser.add_mutually_exclusive_group()
    fmt.add_argument("--format", choices=("markdown", "csv", "json"), default="markdown",
                     help="output format (default: %(default)s)")
    fmt.add_argument("--json", dest="format", action="store_const", const="json", help="same as --format json")
    fmt.add_argument("--csv", dest="format", action="store_const", const="csv", help="same as --format csv")
    fmt.add_argument("--markdown", dest="format", action="store_const", const="markdown",
                     help="same as --format markdown")
    parser.add_argument("--overall", choices=OVERALL_MODES, default="routes",
                        help="Overall = mean over all routes (routes, default) or mean of the track figures "
                             "(tracks, what the paper's numbers are)")
    parser.add_argument("--per-km", action="store_true", help="add infractions per km driven")
    parser.add_argument("--per-route", action="store_true",
                        help="add a table of every route: mean DS, RC, IS and the status of each run")
    parser.add_argument("--decimals", type=int, default=2, metavar="N", help="Markdown decimals (default: 2)")
    parser.add_argument("-o", "--output", metavar="FILE", help="write the report here instead of stdout")
    return parser


def _load(paths: list[str]) -> list[ResultsFile]:
    return [load_results(p) for p in paths]


def main(argv: list[str] | None = None, *, stdout: TextIO | None = None, stderr: TextIO | None = None) -> int:
    stdout = stdout if stdout is not None else sys.stdout
    stderr = stderr if stderr is not None else sys.stderr
    parser = build_parser()
    try:
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code) if isinstance(exc.code, int) else 2

    method_paths = {t: getattr(args, t) for t in TRACKS}
    baseline_paths = {t: getattr(args, f"baseline_{t}") for t in TRACKS}
    if not any(method_paths.values()):
        print(f"{PROG}: error: no results files: give --tiny, --short and/or --long FILE ...", file=stderr)
        return 2
    if args.decimals < 0:
        print(f"{PROG}: error: --decimals must be >= 0", file=stderr)
        return 2
    try:
        refuse_overwriting({"--output": args.output}, [("a results file", p) for group in (method_paths, baseline_paths)
                                                       for paths in group.values() for p in paths])
    except InputError as exc:
        print(f"{PROG}: error: {exc}", file=stderr)
        return 2

    method_files = {t: _load(p) for t, p in method_paths.items()}
    baseline_files = {t: _load(p) for t, p in baseline_paths.items()}
    problems: list[Problem] = []
    for group in (method_files, baseline_files):
        for t in TRACKS:
            for f in group[t]:
                problems.extend(f.problems)
        problems.extend(consistency_warnings(group))

    method = summarize(args.name, method_files, args.overall)
    has_baseline = any(baseline_paths.values())
    baseline = summarize(args.baseline_name, baseline_files, args.overall) if has_baseline else None

    bad = any(p.severity == "error" for p in problems)
    for t in TRACKS:
        if method_paths[t] and method.scopes[t] is None:
            problems.append(Problem(f"--{t}", "no readable results file; track left out", "error"))
        if baseline is not None and baseline_paths[t] and baseline.scopes[t] is None:
            problems.append(Problem(f"--baseline-{t}", "no readable results file; no comparison", "error"))
        if baseline is not None and method.scopes[t] is not None and not baseline_paths[t]:
            problems.append(Problem(f"--baseline-{t}", f"not given; no comparison for {t}", "note"))
    for p in problems:
        print(str(p), file=stderr)
    if method.scopes["overall"] is None:
        print(f"{PROG}: error: none of the results files could be read; nothing to report", file=stderr)
        return 2
    bad = bad or any(p.severity == "error" for p in problems)
    if baseline is not None and baseline.scopes["overall"] is None:
        baseline = None

    if args.format == "json":
        text = render_json(method, baseline, problems)
    elif args.format == "csv":
        text = render_csv(method, baseline, per_km=args.per_km, per_route=args.per_route)
    else:
        text = render_markdown(method, baseline, decimals=args.decimals, per_km=args.per_km,
                               per_route=args.per_route)

    if args.output:
        try:
            Path(args.output).write_text(text, encoding="utf-8")
        except OSError as exc:
            print(f"{args.output}: error: cannot write report ({exc})", file=stderr)
            return 2
    else:
        stdout.write(text)
    return 1 if bad else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
