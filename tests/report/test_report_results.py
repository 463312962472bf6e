"""Parsing and validation of single leaderboard results files (tls_assist.report.results)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tls_assist.report.results import check_global_record, load_results, parse_results

FIXTURES = Path(__file__).resolve().parent / "fixtures"


def fx(name: str) -> str:
    return str(FIXTURES / f"{name}.json")


# (file, routes, per-route (RC, IS, DS), statuses) -- DS = RC x IS by hand
@pytest.mark.parametrize("name, expected", [
    ("method_tiny_r1", [(100, 1.0, 100), (100, 0.7, 70), (50, 0.8, 40), (20, 1.0, 20)]),
    ("method_tiny_r2", [(100, 0.6, 60), (100, 0.49, 49), (40, 1.0, 40), (100, 1.0, 100)]),
    ("method_tiny_r3", [(100, 1.0, 100), (30, 0.7, 21), (100, 0.65, 65), (60, 0.5, 30)]),
    ("method_long_r1", [(25, 0.7, 17.5), (100, 0.56, 56)]),
    ("baseline_short_r1", [(50, 0.7, 35), (40, 1.0, 40)]),
])
def test_route_scores_recomputed(name, expected):
    f = load_results(fx(name))
    assert f.ok, [str(p) for p in f.problems]
    got = [(r.rc, r.is_factor, r.ds) for r in f.records]
    assert got == [pytest.approx(e) for e in expected]


def test_record_fields():
    f = load_results(fx("method_tiny_r1"))
    r = f.records[2]
    assert (r.route_id, r.index, r.status) == ("RouteScenario_2", 2, "Failed - Agent deviated from the route")
    assert r.route_length_m == 120.0
    assert r.driven_km == pytest.approx(0.06)
    assert r.count("stop_sign") == 1 and r.count("route_deviation") == 1 and r.count("red_light") == 0
    assert r.infractions["stop_infraction"][0].startswith("Agent ran a stop with id=")
    assert f.progress == (4, 4) and f.entry_status == "Finished with agent errors"


@pytest.mark.parametrize("name, count_type, counts", [
    ("method_tiny_r2", "collisions", [1, 0, 0, 0]),
    ("method_tiny_r2", "red_light", [0, 2, 0, 0]),
    ("method_tiny_r2", "blocked", [0, 0, 1, 0]),
    ("method_tiny_r3", "collisions", [0, 0, 1, 1]),
    ("method_tiny_r3", "timeouts", [0, 0, 0, 1]),
    ("method_tiny_r1", "timeouts", [0, 0, 0, 1]),
])
def test_infraction_types(name, count_type, counts):
    assert [r.count(count_type) for r in load_results(fx(name)).records] == counts


@pytest.mark.parametrize("name, verdict", [
    ("method_tiny_r1", "buggy_per_km"),   # LMDrive's statistics manager: per km without / 100
    ("baseline_tiny_r2", "buggy_per_km"),
    ("method_short_r1", "per_km"),        # upstream-fixed formula
    ("method_long_r2", "per_km"),
])
def test_global_record_formula_detected(name, verdict):
    data = json.loads(Path(fx(name)).read_text())
    assert check_global_record(data, load_results(fx(name)).records) == verdict


def test_buggy_global_record_is_100x_too_small_and_ignored():
    data = json.loads(Path(fx("method_tiny_r1")).read_text())
    g = data["_checkpoint"]["global_record"]["infractions"]
    # one red light on route 1 (80 m, RC 100): 1 / 0.08 km = 12.5 per km; the bug writes 0.125
    assert g["red_light"] == pytest.approx(0.125)
    f = load_results(fx("method_tiny_r1"))
    assert f.ok
    assert [p.severity for p in f.problems] == ["note"]
    assert "pre-fix formula (100x too small)" in f.problems[0].message
    assert sum(r.count("red_light") for r in f.records) == 1


@pytest.mark.parametrize("name, fragments", [
    ("bad_truncated", ["truncated JSON", "line "]),
    ("bad_missing_records", ["missing key '_checkpoint.records'"]),
    ("bad_unfinished", ["unfinished run", "[3, 16]", "only 3 of 16 routes done"]),
    ("bad_missing_score", ["records[1] (RouteScenario_33)", "'scores.score_penalty'"]),
])
def test_bad_files_collect_a_clear_problem(name, fragments):
    f = load_results(fx(name))
    assert not f.ok and f.records == []
    line = str(f.errors[0])
    assert line.startswith(fx(name) + ": error: ")
    assert line.endswith("; file skipped")
    for fragment in fragments:
        assert fragment in line
    assert "\n" not in line


@pytest.mark.parametrize("text, fragment", [
    ("", "empty file"),
    ("   \n", "empty file"),
    ("[1, 2]", "top level is a JSON list"),
    ('{"values": []}', "missing key '_checkpoint'"),
    ('{"_checkpoint": {"records": [], "progress": [0, 0]}}', "'_checkpoint.records' is empty"),
    ('{"_checkpoint": {"records": {}, "progress": [1, 1]}}', "'_checkpoint.records' is a dict"),
    ('{"_checkpoint": {"records": [{"route_id": "RouteScenario_1"}]}}', "missing key '_checkpoint.progress'"),
    ('{"_checkpoint": {"progress": [1, 1], "records": [{"route_id": "R", "status": "Completed",'
     ' "scores": {"score_route": 120, "score_penalty": 1}, "infractions": {}}]}}', "expected a number in [0, 100]"),
    ('{"_checkpoint": {"progress": [1, 1], "records": [{"route_id": "R", "status": "Completed",'
     ' "scores": {"score_route": 100, "score_penalty": "1"}, "infractions": {}}]}}', "expected a number in [0, 1]"),
    ('{"_checkpoint": {"progress": [1, 1], "records": [{"route_id": "R", "status": "Completed",'
     ' "scores": {"score_route": 100, "score_penalty": 1}, "infractions": {"red_light": 2}}]}}',
     "'infractions.red_light' is 2, expected a list"),
    ('{"_checkpoint": {"progress": [2, 2], "records": [{"route_id": "R", "status": "Completed",'
     ' "scores": {"score_route": 100, "score_penalty": 1}, "infractions": {}}]}}', "has 1 entries"),
    ('{"_checkpoint": {"progress": [1, 1], "records": [', "truncated JSON"),
    ('{"_checkpoint": {"progress": [1, 1] "records": []}}', "invalid JSON at line 1"),
])
def test_malformed_documents(tmp_path, text, fragment):
    path = tmp_path / "results.json"
    path.write_text(text)
    f = load_results(path)
    assert not f.ok
    assert any(fragment in p.message for p in f.errors), [str(p) for p in f.problems]


def test_missing_file():
    f = load_results("/nonexistent/results.json")
    assert not f.ok and "file not found" in str(f.errors[0])


def test_inconsistent_score_composed_warns_and_uses_rc_times_is():
    data = {"_checkpoint": {"progress": [1, 1], "records": [
        {"route_id": "RouteScenario_5", "index": 0, "status": "Completed", "meta": {"route_length": 100.0},
         "scores": {"score_route": 80.0, "score_penalty": 0.5, "score_composed": 55.0},
         "infractions": {k: [] for k in ("collisions_pedestrian", "collisions_vehicle", "collisions_layout",
                                         "red_light", "stop_infraction", "outside_route_lanes", "route_dev",
                                         "route_timeout")}}]}}
    f = parse_results(data, "x.json")
    assert f.ok
    assert f.records[0].ds == pytest.approx(40.0)
    messages = [str(p) for p in f.problems]
    assert any("x.json: warning:" in m and "score_composed" in m for m in messages)
    # an older leaderboard without vehicle_blocked: counted as 0, said once
    assert any("lack 'infractions.vehicle_blocked'" in m for m in messages)
    assert f.records[0].count("blocked") == 0


def _record(route_id="RouteScenario_5", index=0, length=100.0):
    return {"route_id": route_id, "index": index, "status": "Completed", "meta": {"route_length": length},
            "scores": {"score_route": 100.0, "score_penalty": 1.0, "score_composed": 100.0},
            "infractions": {k: [] for k in ("collisions_pedestrian", "collisions_vehicle", "collisions_layout",
                                            "red_light", "stop_infraction", "outside_route_lanes", "route_dev",
                                            "route_timeout", "vehicle_blocked")}}


@pytest.mark.parametrize("records, fragment, length", [
    ([_record(length=-4500.0)], "'meta.route_length' is -4500 m, below 0; this route's km driven are left out", None),
    ([_record(), _record()], "route RouteScenario_5 (index 0) has 2 records in this file", 100.0),
])
def test_implausible_records_are_counted_with_a_warning(records, fragment, length):
    f = parse_results({"_checkpoint": {"progress": [len(records), len(records)], "records": records}}, "x.json")
    assert f.ok and len(f.records) == len(records)
    assert any("x.json: warning:" in str(p) and fragment in str(p) for p in f.problems)
    assert f.records[0].route_length_m == length
