"""Leaderboard scoring on hand-made event lists (no simulator)."""

import pytest

from tls_assist.sim.scoring import Event, global_scores, infraction_score, results_document, score_route


def test_clean_completed_route_scores_100():
    s = score_route("r", [], progress=1.0, completed=True)
    assert (s.rc, s.is_, s.ds, s.status) == (100.0, 1.0, 100.0, "Completed")
    assert s.counts == {"red_light": 0, "stop_sign": 0, "speeding": 0, "collisions": 0, "route_dev": 0, "timeout": 0}


def test_factors_multiply():
    events = [Event("red_light", 1), Event("red_light", 2), Event("stop_sign", 3), Event("collision_vehicle", 4),
              Event("collision_layout", 5), Event("collision_pedestrian", 6)]
    s = score_route("r", events, 1.0, True)
    assert s.is_ == pytest.approx(0.7 * 0.7 * 0.8 * 0.6 * 0.65 * 0.5)
    assert s.ds == pytest.approx(100 * s.is_)
    assert s.counts["red_light"] == 2 and s.counts["collisions"] == 3 and s.counts["stop_sign"] == 1


def test_speeding_is_counted_not_scored():
    s = score_route("r", [Event("speeding", 1), Event("speeding", 5)], 1.0, True)
    assert s.is_ == 1.0 and s.counts["speeding"] == 2


def test_off_lane_factor():
    assert infraction_score([], outside_route_pct=25.0) == pytest.approx(0.75)
    assert infraction_score([Event("red_light")], outside_route_pct=10.0) == pytest.approx(0.7 * 0.9)


@pytest.mark.parametrize("kind,status", [("route_dev", "Failed - Agent deviated from the route"),
                                         ("timeout", "Failed - Agent timed out"),
                                         ("blocked", "Failed - Agent got blocked")])
def test_terminal_events_end_route_without_factor(kind, status):
    events = [Event("red_light", 1.0), Event(kind, 5.0), Event("red_light", 9.0)]  # the last one is after the end
    s = score_route("r", events, progress=0.42, completed=True)
    assert s.status == status
    assert s.rc == pytest.approx(42.0)
    assert s.is_ == pytest.approx(0.7)
    assert s.ds == pytest.approx(42.0 * 0.7)
    assert s.counts["red_light"] == 1


def test_incomplete_route_rc_is_progress():
    s = score_route("r", [], progress=0.3, completed=False)
    assert s.rc == pytest.approx(30.0) and s.status == "Failed"


def test_global_scores_are_means_over_routes_not_products_of_means():
    a = score_route("a", [Event("red_light")], 1.0, True)  # DS 70
    b = score_route("b", [], 0.5, False)  # DS 50
    g = global_scores([a, b])
    assert g["DS"] == pytest.approx(60.0)
    assert g["RC"] == pytest.approx(75.0)
    assert g["IS"] == pytest.approx(0.85)
    assert g["DS"] != pytest.approx(g["RC"] * g["IS"])
    assert g["infractions"]["red_light"] == 1


def test_results_document_reads_back_with_report_module():
    from tls_assist.report.results import parse_results

    scores = [score_route("tiny-1", [Event("red_light", 3)], 1.0, True),
              score_route("tiny-2", [Event("stop_sign", 4), Event("timeout", 9)], 0.6, False)]
    doc = results_document(scores)
    parsed = parse_results(doc)
    assert parsed.ok, parsed.problems if hasattr(parsed, "problems") else None
    assert [r.count("red_light") for r in parsed.records] == [1, 0]
    assert [r.count("stop_sign") for r in parsed.records] == [0, 1]
    assert doc["_checkpoint"]["records"][1]["status"] == "Failed - Agent timed out"
    assert doc["_checkpoint"]["records"][1]["scores"]["score_composed"] == pytest.approx(60 * 0.8)


def test_unknown_event_type_rejected():
    with pytest.raises(ValueError):
        Event("jaywalking")
