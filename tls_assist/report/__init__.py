"""Result tables from CARLA leaderboard 1.0 results JSON files (LangAuto Tiny / Short / Long).

* :mod:`tls_assist.report.results` - read and validate one results file into :class:`RouteRecord` entries.
* :mod:`tls_assist.report.tables` - aggregate over routes, repetitions and tracks; compare with a baseline;
  render Markdown, CSV and JSON.
* :mod:`tls_assist.report.cli` - ``main(argv)`` for the ``tls-assist report`` subcommand.
"""

from tls_assist.report.results import INFRACTION_KEYS, INFRACTION_TYPES, Problem, ResultsFile, RouteRecord, load_results
from tls_assist.report.tables import MethodSummary, ScopeSummary, compare, summarize

__all__ = [
    "INFRACTION_KEYS",
    "INFRACTION_TYPES",
    "MethodSummary",
    "Problem",
    "ResultsFile",
    "RouteRecord",
    "ScopeSummary",
    "compare",
    "load_results",
    "summarize",
]
