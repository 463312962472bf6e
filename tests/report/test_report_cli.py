"""``tls-assist report`` end to end: Markdown, CSV and JSON output, stderr lines, exit status."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

from tls_assist.report.cli import main

FIXTURES = Path(__file__).resolve().parent / "fixtures"


def fx(*names: str) -> list[str]:
    return [str(FIXTURES / f"{n}.json") for n in names]


METHOD = (["--tiny", *fx("method_tiny_r1", "method_tiny_r2", "method_tiny_r3"),
           "--short", *fx("method_short_r1", "method_short_r2"),
           "--long", *fx("method_long_r1", "method_long_r2")])
BASELINE = (["--baseline-tiny", *fx("baseline_tiny_r1", "baseline_tiny_r2"),
             "--baseline-short", *fx("baseline_short_r1"), "--baseline-long", *fx("baseline_long_r1")])
BAD = fx("bad_truncated", "bad_missing_records", "bad_unfinished", "bad_missing_score")


def run(argv):
    out, err = io.StringIO(), io.StringIO()
    code = main(argv, stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


def test_json_output():
    code, out, err = run(METHOD + ["--json"])
    assert code == 0
    data = json.loads(out)
    assert set(data["tracks"]) == {"tiny", "short", "long", "overall"}
    expected = {"tiny": (173.75 / 3, 75.0, 2.36 / 3), "short": (61.0, 75.0, 0.775), "long": (45.875, 62.5, 0.765),
                "overall": (1336.25 / 24, 71.875, 18.68 / 24)}
    for scope, (ds, rc, is_) in expected.items():
        t = data["tracks"][scope]
        assert all(isinstance(t[k], float) for k in ("DS", "RC", "IS"))
        assert (t["DS"], t["RC"], t["IS"]) == (pytest.approx(ds), pytest.approx(rc), pytest.approx(is_))
    assert data["tracks"]["overall"]["infractions"] == pytest.approx(
        {"red_light": 17 / 6, "stop_sign": 11 / 6, "collisions": 1.5, "route_deviation": 5 / 3,
         "timeouts": 5 / 3, "blocked": 5 / 6})
    assert data["baseline"] is None and data["relative_change"] is None
    # the per-km-bug files: a note each, exit status unaffected
    assert err.count("note: global_record per-km") == 3


def test_json_with_baseline_and_overall_tracks():
    code, out, _ = run(METHOD + BASELINE + ["--json", "--overall", "tracks", "--name", "TLS-Assist",
                                            "--baseline-name", "LMDrive"])
    assert code == 0
    data = json.loads(out)
    assert data["name"] == "TLS-Assist" and data["baseline"]["name"] == "LMDrive"
    assert data["overall_mode"] == "tracks"
    assert data["tracks"]["overall"]["DS"] == pytest.approx((173.75 / 3 + 61 + 45.875) / 3)
    assert data["baseline"]["tracks"]["overall"]["DS"] == pytest.approx((43.9375 + 37.5 + 45) / 3)
    change = data["relative_change"]["overall"]["infractions"]
    assert change["red_light"] == pytest.approx((17 / 6 - 4.5) / 4.5 * 100)
    assert change["collisions"] is None


def test_markdown_tables():
    code, out, _ = run(METHOD + BASELINE + ["--name", "TLS-Assist", "--baseline-name", "LMDrive"])
    assert code == 0
    lines = out.splitlines()
    header = next(line for line in lines if line.startswith("| Method | Tiny DS"))
    assert header.count("|") == 14  # Method + 4 scopes x 3
    assert "| LMDrive | 43.94 | 57.50 | 0.80 | 37.50 | 45.00 | 0.85 | 45.00 | 62.50 | 0.75 | 42.59 | 55.62 | 0.80 |" in lines
    assert "| TLS-Assist | 57.92 | 75.00 | 0.79 | 61.00 | 75.00 | 0.78 | 45.88 | 62.50 | 0.77 | 55.68 | 71.88 | 0.78 |" in lines
    assert ("| Overall | TLS-Assist | 2.83 (-37%) | 1.83 (+22%) | 1.50 (n/a) | 1.67 (-58%) | 1.67 (+11%) "
            "| 0.83 (n/a) |") in lines
    assert "| Overall | LMDrive | 4.50 | 1.50 | 0.00 | 4.00 | 1.50 | 0.00 |" in lines
    assert "| TLS-Assist | Completed | 2.33 | 1.00 | 0.50 | 3.83 |" in lines
    assert "| TLS-Assist | Failed - Agent got blocked | 0.33 | 0.00 | 0.50 | 0.83 |" in lines
    assert "Infractions per km" not in out


def test_markdown_per_km_and_decimals():
    code, out, _ = run(METHOD + ["--per-km", "--decimals", "1"])
    assert code == 0
    assert "## Infractions per km" in out
    # Tiny: 0.267 km per run, 4.988 red lights per km (not the files' 100x too small global values)
    assert any(line.startswith("| Tiny | method | 0.267 | 4.988 |") for line in out.splitlines())
    assert "| method | 57.9 | 75.0 | 0.8 |" in out


def test_csv_output():
    code, out, _ = run(METHOD + BASELINE + ["--csv", "--per-km"])
    assert code == 0
    rows = list(csv.DictReader(io.StringIO(out)))
    assert list(rows[0]) == ["section", "method", "track", "metric", "value"]

    def value(section, method, track, metric):
        (row,) = [r for r in rows if (r["section"], r["method"], r["track"], r["metric"]) ==
                  (section, method, track, metric)]
        return row["value"]

    assert float(value("score", "method", "overall", "DS")) == pytest.approx(1336.25 / 24)
    assert float(value("score", "baseline", "tiny", "IS")) == pytest.approx(0.79875)
    assert float(value("infractions", "method", "tiny", "red_light")) == pytest.approx(4 / 3)
    assert float(value("infractions_raw", "method", "tiny", "collisions_layout")) == pytest.approx(1 / 3)
    assert float(value("status", "method", "overall", "Completed")) == pytest.approx(23 / 6)
    assert value("runs", "method", "tiny", "repetitions") == "3"
    assert float(value("per_km", "method", "long", "red_light")) == pytest.approx(1 / 0.925)
    assert float(value("relative_change_pct", "method", "overall", "route_deviation")) == pytest.approx(-58.3333333)
    assert value("relative_change_pct", "method", "overall", "collisions") == ""


def test_bad_files_reported_and_rest_still_printed(tmp_path):
    empty = tmp_path / "empty.json"
    empty.write_text("")
    code, out, err = run(METHOD + ["--long", *BAD, "--short", str(empty), "--json"])
    assert code == 1
    data = json.loads(out)
    assert data["tracks"]["long"]["DS"] == pytest.approx(45.875)  # bad files add nothing
    assert data["tracks"]["long"]["repetitions"] == 2
    errors = [line for line in err.splitlines() if ": error: " in line]
    assert len(errors) == 5
    for path, fragment in [(BAD[0], "truncated JSON"), (BAD[1], "missing key '_checkpoint.records'"),
                           (BAD[2], "unfinished run: '_checkpoint.progress' is [3, 16]"),
                           (BAD[3], "'scores.score_penalty'"), (str(empty), "empty file")]:
        assert any(line.startswith(f"{path}: error: ") and fragment in line for line in errors), (path, err)
    assert len(data["skipped_files"]["long"]) == 4


def test_nothing_readable_is_exit_2():
    code, out, err = run(["--tiny", *BAD, "--json"])
    assert code == 2 and out == ""
    assert "nothing to report" in err
    assert err.count(": error: ") >= 4


def test_bad_baseline_track_is_exit_1_without_comparison():
    code, out, err = run(METHOD + ["--baseline-tiny", *fx("bad_truncated"), "--json"])
    assert code == 1
    data = json.loads(out)
    assert data["baseline"] is None
    assert "--baseline-tiny: error: no readable results file" in err


def test_partial_baseline_compares_only_given_tracks():
    code, out, err = run(METHOD + ["--baseline-tiny", *fx("baseline_tiny_r1", "baseline_tiny_r2"), "--json"])
    assert code == 0
    data = json.loads(out)
    assert data["relative_change"]["tiny"]["DS"] == pytest.approx((173.75 / 3 - 43.9375) / 43.9375 * 100)
    assert data["relative_change"]["short"] is None
    assert "--baseline-short: note: not given" in err


@pytest.mark.parametrize("argv", [
    [],                                        # no files
    ["--json"],                                # still no files
    ["--tiny"],                                # flag without a file
    ["--json", "--csv", "--tiny", "x.json"],   # two formats
    ["--overall", "median", "--tiny", "x.json"],
    ["--bogus"],
])
def test_usage_errors_exit_2(argv):
    code, out, _ = run(argv)
    assert code == 2 and out == ""


def test_help_exit_0():
    code, out, _ = run(["--help"])
    assert code == 0
    assert out.startswith("usage: tls-assist report") and "--baseline-tiny" in out


def test_usage_error_message_goes_to_stderr():
    code, _, err = run(["--overall", "median", "--tiny", "x.json"])
    assert code == 2 and "invalid choice: 'median'" in err


def test_output_file(tmp_path):
    target = tmp_path / "report.md"
    code, out, _ = run(METHOD + ["-o", str(target)])
    assert code == 0 and out == ""
    assert target.read_text().startswith("# Leaderboard results")


@pytest.mark.parametrize("flag", ["--tiny", "--baseline-tiny"])
def test_an_output_file_that_is_a_results_file_is_refused_and_kept(tmp_path, flag):
    victim = tmp_path / "results.json"
    victim.write_bytes(Path(fx("method_tiny_r1")[0]).read_bytes())
    before = victim.read_bytes()
    code, out, err = run(["--tiny", *fx("method_tiny_r2"), flag, str(victim), "-o", str(victim)])
    assert code == 2 and out == ""
    assert "--output" in err and "writing there would overwrite it" in err
    assert victim.read_bytes() == before


def test_per_route_markdown_json_csv():
    code, out, _ = run(METHOD + ["--per-route"])
    assert code == 0
    # Tiny route 2 over the three runs: DS 40, 40, 65 -> 48.33; RC 50, 40, 100 -> 63.33; IS .8, 1, .65 -> .8167
    assert "| Tiny | RouteScenario_2 | method | 48.33 | 63.33 | 0.82 | deviated, blocked, completed |" in out
    code, out, _ = run(METHOD + ["--json"])
    routes = {(r["track"], r["route_id"]): r for r in json.loads(out)["routes"]}
    assert len(routes) == 8
    r = routes[("long", "RouteScenario_33")]
    assert (r["DS"], r["RC"], r["IS"]) == (pytest.approx(58.0), pytest.approx(87.5), pytest.approx(0.68))
    assert r["statuses"] == ["Completed", "Failed - Agent timed out"]
    code, out, _ = run(METHOD + ["--csv", "--per-route"])
    rows = {(r["section"], r["track"], r["metric"]): r["value"] for r in csv.DictReader(io.StringIO(out))}
    assert float(rows[("route_DS", "tiny", "RouteScenario_2")]) == pytest.approx(145 / 3)
    assert float(rows[("route_completed", "tiny", "RouteScenario_1")]) == pytest.approx(2 / 3)
