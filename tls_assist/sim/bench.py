"""``tls-assist sim bench``: every agent on a set of routes; leaderboard results files per agent and track, and
one comparison table (Markdown + JSON) with the benchmark targets checked."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Sequence

from tls_assist.sim import scoring
from tls_assist.sim.agents import AGENTS

COLUMNS = ("red_light", "stop_sign", "speeding", "collisions", "route_dev", "timeout")


def summarize(results: dict[str, list[Any]]) -> dict[str, Any]:
    """results: agent -> list of EpisodeResult. Returns the comparison document."""
    agents: dict[str, Any] = {}
    for agent, episodes in results.items():
        scores = [e.score for e in episodes]
        g = scoring.global_scores(scores)
        frames = sum(e.frames for e in episodes)
        agents[agent] = {
            "routes": [f"{e.route}@{e.seed}" for e in episodes], "RC": g["RC"], "IS": g["IS"], "DS": g["DS"],
            "infractions": g["infractions"], "frames": frames,
            "sim_s": sum(e.sim_s for e in episodes), "wall_s": sum(e.wall_s for e in episodes),
            "per_route": [e.summary() for e in episodes],
        }
    doc: dict[str, Any] = {"agents": agents, "targets": targets(agents)}
    return doc


def targets(agents: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if "tls-assist" in agents and "no-notice" in agents:
        tls = agents["tls-assist"]["infractions"]
        base = agents["no-notice"]["infractions"]
        v_tls, v_base = tls["red_light"] + tls["stop_sign"], base["red_light"] + base["stop_sign"]
        reduction = None if v_base == 0 else 100.0 * (v_base - v_tls) / v_base
        out["violation_reduction_pct"] = reduction
        out["violations"] = {"tls-assist": v_tls, "no-notice": v_base}
        out["violation_target_met"] = reduction is not None and reduction >= 80.0
    if "tls-assist" in agents and "oracle" in agents:
        o, t = agents["oracle"]["DS"], agents["tls-assist"]["DS"]
        gap = None if o == 0 else 100.0 * (o - t) / o
        out["ds_gap_to_oracle_pct"] = gap
        out["ds_target_met"] = gap is not None and gap <= 5.0
    return out


def render_markdown(doc: dict[str, Any], title: str = "Closed-loop benchmark (MetaDrive)") -> str:
    agents = doc["agents"]
    first = next(iter(agents.values()), None)
    routes = first["routes"] if first else []
    lines = [f"## {title}", "", f"Routes ({len(routes)}): {', '.join(routes)}", "",
             "| agent | DS | RC | IS | red light | stop sign | speeding | collisions | route dev. | timeouts |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    base = agents.get("no-notice")
    for name, a in agents.items():
        cells = []
        for key in COLUMNS:
            n = a["infractions"][key]
            cell = str(n)
            if base is not None and name != "no-notice" and key in ("red_light", "stop_sign"):
                b = base["infractions"][key]
                if b:
                    cell += f" ({100.0 * (n - b) / b:+.0f}%)"
            cells.append(cell)
        lines.append(f"| {name} | {a['DS']:.2f} | {a['RC']:.2f} | {a['IS']:.3f} | " + " | ".join(cells) + " |")
    t = doc.get("targets", {})
    lines.append("")
    if "violation_reduction_pct" in t:
        r = t["violation_reduction_pct"]
        lines.append(f"- Red-light + stop-sign violations: tls-assist {t['violations']['tls-assist']}, no-notice "
                     f"{t['violations']['no-notice']}: "
                     + ("n/a" if r is None else f"{r:.0f}% fewer") + f" (target >= 80%: "
                     f"{'met' if t['violation_target_met'] else 'NOT met'})")
    if "ds_gap_to_oracle_pct" in t:
        g = t["ds_gap_to_oracle_pct"]
        lines.append("- Driving score vs oracle: " + ("n/a" if g is None else f"{g:.1f}% below")
                     + f" (target <= 5%: {'met' if t['ds_target_met'] else 'NOT met'})")
    lines.append("")
    lines.append("Per route (DS / RC / IS):")
    lines.append("")
    names = list(agents)
    lines.append("| route | " + " | ".join(names) + " |")
    lines.append("|---|" + "---:|" * len(names))
    for i, route in enumerate(routes):
        row = []
        for name in names:
            r = agents[name]["per_route"][i]
            row.append(f"{r['DS']:.1f} / {r['RC']:.0f} / {r['IS']:.2f}")
        lines.append(f"| {route} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def _episode(route: str, agent: str, kwargs: dict[str, Any]) -> Any:
    from tls_assist.sim.runner import run_episode

    return run_episode(route, agent, **kwargs)


def run_bench(routes: Sequence[str], agents: Sequence[str] = AGENTS, out_dir: str | Path = "sim_bench",
              say: Callable[[str], None] = print, jobs: int = 1, **episode_kwargs: Any) -> dict[str, Any]:
    """Each episode runs in its own process (MetaDrive keeps one engine per process); ``jobs`` at a time (with
    jobs > 1 each pipeline gets one inference thread)."""
    import concurrent.futures
    import multiprocessing

    from tls_assist.sim.routes import get_route

    # names checked here, before any episode: in the workers a typo would surface only after the others ran
    for route in routes:
        get_route(route)
    unknown = [a for a in agents if a not in AGENTS]
    if unknown:
        raise KeyError(f"unknown agent {unknown[0]!r}; known: {', '.join(AGENTS)}")
    if not routes or not agents:
        raise ValueError("a bench needs at least one route and one agent")
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, list[Any]] = {a: [] for a in agents}
    if jobs > 1:
        extra = dict(episode_kwargs.get("pipeline_overrides") or {})
        extra.setdefault("detection.threads", 1)
        episode_kwargs = {**episode_kwargs, "pipeline_overrides": extra}
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx,
                                                max_tasks_per_child=1) as pool:
        futures = {(agent, route): pool.submit(_episode, route, agent, episode_kwargs)
                   for agent in agents for route in routes}
        for agent in agents:
            for route in routes:
                r = futures[(agent, route)].result()
                results[agent].append(r)
                say(f"{agent:>10} {route:>8}: DS {r.score.ds:6.2f} RC {r.score.rc:6.2f} IS {r.score.is_:.3f} "
                    f"{r.score.counts} ({r.wall_s:.0f} s, {r.fps:.1f} fps)")
            _write(out, agent, results)
    return summarize(results)


def _write(out: Path, agent: str, results: dict[str, list[Any]]) -> None:
    """<agent>/<track>.json (leaderboard results files, readable by ``tls-assist report``), bench.json, bench.md."""
    by_track: dict[str, list[Any]] = {}
    for r in results[agent]:
        by_track.setdefault(r.route.split("-")[0], []).append(r.score)
    for track, scores in by_track.items():
        path = out / agent / f"{track}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(scoring.results_document(scores), indent=2))
    doc = summarize({a: v for a, v in results.items() if v})
    (out / "bench.json").write_text(json.dumps(doc, indent=2))
    (out / "bench.md").write_text(render_markdown(doc))
