"""Aggregation over routes, repetitions and tracks, and the baseline comparison (tls_assist.report.tables).

Expected values are computed by hand from the route lists in fixtures/make_fixtures.py:

Tiny (4 routes, 3 repetitions)   DS 57.5, 62.25, 54  -> 57.9167   RC 67.5, 85, 72.5 -> 75   IS .875, .7725, .7125 -> .78667
Short (2 routes, 2 repetitions)  DS 54, 68 -> 61                  RC 70, 80 -> 75           IS .75, .8 -> .775
Long (2 routes, 2 repetitions)   DS 36.75, 55 -> 45.875           RC 62.5, 62.5 -> 62.5     IS .63, .9 -> .765
Overall (routes: 4/2/2 weights)  DS 1336.25/24 = 55.6771          RC 575/8 = 71.875         IS 18.68/24 = .77833
Overall (tracks: plain mean)     DS 164.7917/3 = 54.9306          RC 212.5/3 = 70.8333      IS 2.32667/3 = .77556
Baseline: Tiny DS 43.9375 RC 57.5 IS .79875; Short 37.5/45/.85; Long 45/62.5/.75; Overall 42.59375/55.625/.799375
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tls_assist.report.results import load_results
from tls_assist.report.tables import compare, consistency_warnings, relative_change, summarize

FIXTURES = Path(__file__).resolve().parent / "fixtures"


def files(*names: str):
    return [load_results(FIXTURES / f"{n}.json") for n in names]


def method_files():
    return {"tiny": files("method_tiny_r1", "method_tiny_r2", "method_tiny_r3"),
            "short": files("method_short_r1", "method_short_r2"),
            "long": files("method_long_r1", "method_long_r2")}


def baseline_files():
    return {"tiny": files("baseline_tiny_r1", "baseline_tiny_r2"),
            "short": files("baseline_short_r1"), "long": files("baseline_long_r1")}


SCORES = [
    # (which, overall mode, scope, DS, RC, IS)
    ("method", "routes", "tiny", 173.75 / 3, 75.0, 2.36 / 3),
    ("method", "routes", "short", 61.0, 75.0, 0.775),
    ("method", "routes", "long", 45.875, 62.5, 0.765),
    ("method", "routes", "overall", 1336.25 / 24, 71.875, 18.68 / 24),
    ("method", "tracks", "overall", (173.75 / 3 + 61 + 45.875) / 3, 212.5 / 3, (2.36 / 3 + 0.775 + 0.765) / 3),
    ("method", "tracks", "tiny", 173.75 / 3, 75.0, 2.36 / 3),
    ("baseline", "routes", "tiny", 43.9375, 57.5, 0.79875),
    ("baseline", "routes", "short", 37.5, 45.0, 0.85),
    ("baseline", "routes", "long", 45.0, 62.5, 0.75),
    ("baseline", "routes", "overall", 42.59375, 55.625, 0.799375),
]


@pytest.mark.parametrize("which, mode, scope, ds, rc, is_", SCORES)
def test_scores(which, mode, scope, ds, rc, is_):
    inputs = method_files() if which == "method" else baseline_files()
    s = summarize(which, inputs, mode).scopes[scope]
    assert (s.DS, s.RC, s.IS) == (pytest.approx(ds), pytest.approx(rc), pytest.approx(is_))


INFRACTIONS = [
    # scope: red_light, stop_sign, collisions, route_deviation, timeouts, blocked  (sum per run, mean over runs)
    ("tiny", [4 / 3, 1 / 3, 1.0, 2 / 3, 2 / 3, 1 / 3]),
    ("short", [0.5, 0.5, 0.5, 0.5, 0.5, 0.0]),
    ("long", [1.0, 1.0, 0.0, 0.5, 0.5, 0.5]),
    ("overall", [17 / 6, 11 / 6, 1.5, 5 / 3, 5 / 3, 5 / 6]),
]
TYPES = ["red_light", "stop_sign", "collisions", "route_deviation", "timeouts", "blocked"]


@pytest.mark.parametrize("scope, expected", INFRACTIONS)
def test_infraction_counts(scope, expected):
    s = summarize("m", method_files()).scopes[scope]
    assert list(s.infractions) == TYPES
    assert [s.infractions[t] for t in TYPES] == [pytest.approx(e) for e in expected]


def test_raw_infraction_lists_and_statuses():
    tiny = summarize("m", method_files()).scopes["tiny"]
    assert tiny.infractions_raw["collisions_vehicle"] == pytest.approx(1 / 3)
    assert tiny.infractions_raw["collisions_layout"] == pytest.approx(1 / 3)
    assert tiny.infractions_raw["collisions_pedestrian"] == pytest.approx(1 / 3)
    assert tiny.statuses == pytest.approx({"Completed": 7 / 3, "Failed - Agent deviated from the route": 2 / 3,
                                           "Failed - Agent timed out": 2 / 3, "Failed - Agent got blocked": 1 / 3})
    overall = summarize("m", method_files()).scopes["overall"]
    assert sum(overall.statuses.values()) == pytest.approx(8)  # routes per run over all tracks
    assert overall.routes == 8 and overall.repetitions == 2


def test_per_km_recomputed_from_driven_distance():
    # Tiny driven km per run: 0.25, 0.278, 0.274 -> mean 0.802 / 3; red lights 4/3 per run -> 4 / 0.802 per km
    tiny = summarize("m", method_files()).scopes["tiny"]
    assert tiny.driven_km == pytest.approx(0.802 / 3)
    assert tiny.per_km["red_light"] == pytest.approx(4 / 0.802)
    # Long: run 1 0.6*0.25 + 0.8*1 = 0.95, run 2 0.3 + 0.6 = 0.9 -> 0.925 km; 1 red light per run
    long = summarize("m", method_files()).scopes["long"]
    assert long.per_km["red_light"] == pytest.approx(1 / 0.925)
    overall = summarize("m", method_files()).scopes["overall"]
    assert overall.driven_km == pytest.approx(0.802 / 3 + 0.35 + 0.925)


@pytest.mark.parametrize("value, base, expected", [
    (5.11, 5.86, (5.11 - 5.86) / 5.86 * 100),
    (3.5, 3.23, (3.5 - 3.23) / 3.23 * 100),
    (0.0, 0.0, 0.0),
    (1.0, 0.0, None),
    (0.0, 2.0, -100.0),
])
def test_relative_change(value, base, expected):
    got = relative_change(value, base)
    assert got == (None if expected is None else pytest.approx(expected))


def test_compare_with_baseline():
    c = compare(summarize("m", method_files()), summarize("b", baseline_files()))
    assert c["overall"]["DS"] == pytest.approx((1336.25 / 24 - 42.59375) / 42.59375 * 100)
    assert c["overall"]["infractions"]["red_light"] == pytest.approx((17 / 6 - 4.5) / 4.5 * 100)   # -37 %
    assert c["overall"]["infractions"]["route_deviation"] == pytest.approx((5 / 3 - 4) / 4 * 100)  # -58 %
    assert c["overall"]["infractions"]["collisions"] is None  # baseline had none
    assert c["tiny"]["infractions"]["red_light"] == pytest.approx((4 / 3 - 2.5) / 2.5 * 100)
    assert c["long"]["RC"] == pytest.approx(0.0)


def test_overall_is_not_compared_against_a_baseline_of_other_tracks():
    baseline = {"tiny": files("baseline_tiny_r1", "baseline_tiny_r2")}
    c = compare(summarize("m", method_files()), summarize("b", baseline))
    assert c["overall"] is None  # 3 tracks against 1: totals are not comparable
    assert c["tiny"]["infractions"]["red_light"] == pytest.approx((4 / 3 - 2.5) / 2.5 * 100)
    assert c["short"] is None and c["long"] is None


def test_bad_files_are_skipped_and_the_rest_reported():
    inputs = method_files()
    inputs["long"] = inputs["long"] + files("bad_unfinished", "bad_missing_records", "bad_missing_score")
    inputs["short"] = inputs["short"] + files("bad_truncated")
    m = summarize("m", inputs)
    assert m.scopes["long"].repetitions == 2 and m.scopes["long"].DS == pytest.approx(45.875)
    assert m.scopes["short"].DS == pytest.approx(61.0)
    assert len(m.skipped["long"]) == 3 and len(m.skipped["short"]) == 1


def test_missing_track_and_overall_over_the_rest():
    m = summarize("m", {"tiny": files("method_tiny_r1"), "short": files("bad_truncated")})
    assert m.scopes["short"] is None and m.scopes["long"] is None
    assert m.scopes["overall"].DS == pytest.approx(57.5)
    assert m.scopes["overall"].tracks_included == ["tiny"]


def test_consistency_warnings():
    inputs = {"tiny": files("method_tiny_r1", "method_tiny_r1"), "short": files("method_short_r1", "method_long_r1")}
    lines = [str(p) for p in consistency_warnings(inputs)]
    assert any("given more than once" in line for line in lines)
    assert any("covers other routes" in line and "lacks RouteScenario_16" in line for line in lines)
    assert consistency_warnings(method_files()) == []


def _scope(scope, ds, rc, is_, routes):
    from tls_assist.report.tables import ScopeSummary
    zero = {t: 0.0 for t in TYPES}
    return ScopeSummary(scope, 3, routes, ds, rc, is_, zero, {}, {}, None, None)


@pytest.mark.parametrize("tracks, overall", [
    # the paper's Table (LMDrive and BEVDriver rows): its Overall is the plain mean of the three tracks
    ([(52.19, 62.33, 0.82), (41.50, 55.63, 0.81), (27.46, 40.36, 0.73)], (40.38, 52.77, 0.79)),
    ([(63.15, 68.31, 0.92), (42.22, 46.00, 0.92), (28.74, 34.79, 0.86)], (44.70, 49.70, 0.90)),
    ([(63.57, 71.44, 0.88), (45.19, 52.77, 0.90), (30.41, 36.48, 0.84)], (46.39, 53.56, 0.87)),
    # (22 of the table's 24 Overall values follow this; LMDrive+TLR RC 56.64 and BEVDriver+TLR RC 55.31 do not,
    # the ablation table's 69.42 / 55.89 track values make them consistent: typos in the main table)
])
def test_overall_tracks_mode_reproduces_the_paper(tracks, overall):
    from tls_assist.report.tables import summarize_overall
    scopes = {t: _scope(t, *v, n) for t, v, n in zip(("tiny", "short", "long"), tracks, (16, 16, 32))}
    s = summarize_overall(scopes, "tracks")
    assert (round(s.DS, 2), round(s.RC, 2), round(s.IS, 2)) == pytest.approx(overall, abs=0.011)
    # the route-weighted mean (16/16/32 routes) differs: the paper's caption and numbers disagree
    w = summarize_overall(scopes, "routes")
    assert w.DS == pytest.approx((16 * tracks[0][0] + 16 * tracks[1][0] + 32 * tracks[2][0]) / 64)
    assert abs(w.DS - overall[0]) > 1.0


@pytest.mark.parametrize("value, base, text", [
    # the paper's infraction table (LMDrive, BEVDriver rows)
    (5.11, 5.86, "(-13%)"), (0.07, 0.37, "(-81%)"), (17.15, 17.13, "(+0%)"), (3.50, 3.23, "(+8%)"),
    (3.62, 3.23, "(+12%)"), (1.34, 3.74, "(-64%)"), (5.84, 11.87, "(-51%)"), (16.11, 17.13, "(-6%)"),
    (0.0, 0.0, "(+0%)"), (1.0, 0.0, "(n/a)"), (17.12, 17.13, "(+0%)"),
])
def test_change_formatting_matches_the_paper(value, base, text):
    from tls_assist.report.tables import _fmt_change
    assert _fmt_change(relative_change(value, base)) == text
