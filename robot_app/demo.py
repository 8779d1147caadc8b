"""``home-emergency demo``: one simulated fall, handled end to end over Zenoh.

A person falls in the office of the example home while the robot is in the
living room. The real tree, skills, world model, perception and simulator run
in this process on one embedded Zenoh session (no sockets, no router); the
demo prints what happened and draws it.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any, TextIO

from interfaces.messages import EmergencyClass
from robot_app.config import AppConfig
from robot_app.launch import EpisodeRun, run_episode
from sim_backend.episode import AudioSpec, Episode, Source
from sim_backend.scene import Scene, load_scene

DEMO_HEATMAP = {
    "hallway": 0.05,
    "living_room": 0.22,
    "kitchen": 0.15,
    "office": 0.33,
    "bedroom_2": 0.06,
    "bedroom": 0.09,
    "bathroom": 0.10,
}


def example_scene_path() -> Path:
    return Path(__file__).resolve().parent.parent / "sim_backend" / "homes" / "example_home.json"


def demo_episode(positive: bool = True, seed: int = 7) -> Episode:
    """The demo: a fall in the office (or, negative, a box falling in the second bedroom)."""
    if positive:
        source = Source("person", "office", (7.4, 2.6), (1.7, 0.5), 0.3, 0.3)
        sound = "person_fall"
    else:
        source = Source("box", "bedroom_2", (10.2, 3.3), (0.5, 0.4), 0.4, 0.2)
        sound = "box_fall"
    return Episode(
        id=f"demo-{'fall' if positive else 'box'}",
        scene="example_home.json",
        seed=seed,
        start=(1.5, 1.5, 0.0),
        hour=10.5,
        heatmap=dict(DEMO_HEATMAP),
        emergency_class=EmergencyClass.FALL,
        positive=positive,
        source=source,
        audio=AudioSpec(sound=sound, pattern="aperiodic"),
    )


def summarise(run: EpisodeRun) -> dict[str, Any]:
    out = run.outcome
    w = run.world
    return {
        "outcome": out.outcome if out is not None else "failed",
        "alert_room": out.alert_room if out is not None else None,
        "source_room": w.episode.source.room,
        "positive": w.episode.positive,
        "steps": w.steps,
        "collisions": w.collisions,
        "rooms_checked": out.rooms_checked if out is not None else [],
        "path_length_m": round(w.path_length, 2),
        "source_seen_step": w.seen_step,
        "verify_calls": w.verify_calls,
        "message": out.message if out is not None else "no outcome",
        "wall_s": round(run.wall_s, 2),
    }


def _deg(rad: float | None) -> str:
    if rad is None:
        return "unknown"
    compass = [
        "east",
        "north-east",
        "north",
        "north-west",
        "west",
        "south-west",
        "south",
        "south-east",
    ]
    return f"{math.degrees(rad):.0f}° ({compass[int(round(math.degrees(rad) / 45.0)) % 8]})"


def print_timeline(run: EpisodeRun, file: TextIO = sys.stdout) -> None:
    """A readable account of the episode from the incident's timeline."""

    def p(*parts: object) -> None:
        print(*parts, file=file)

    ep = run.world.episode
    p(
        f"Episode {ep.id}: {ep.source.kind} in the {ep.source.room} (hidden from the robot); "
        f"robot starts at ({ep.start[0]:.1f}, {ep.start[1]:.1f}) "
        f"in the {run.world.scene.room_at(ep.start[0], ep.start[1])}."
    )
    for e in run.runner_incident.timeline:
        kind = e["kind"]
        if kind == "heard":
            p(
                f"  heard    {e['label']!r} (score {e['score']:.2f}) → {e['emergency_class']}; "
                f"direction {_deg(e.get('direction'))}"
            )
        elif kind == "posterior":
            ranked = sorted(e["rooms"].items(), key=lambda kv: -kv[1])
            p("  infer    P(room | sound): " + ", ".join(f"{r} {v:.2f}" for r, v in ranked))
        elif kind == "target":
            p(f"  go to    {e['room']} (P = {e['p']:.2f})")
        elif kind == "arrived":
            p(f"  arrived  {e['room']}")
        elif kind == "verify" and (e["outcome"] != "no_emergency" or e["context"] == "confirm"):
            p(f"  verify   [{e['context']}] {e['outcome']}: {e['reasoning']}")
        elif kind == "candidate_rejected":
            p("  verify   not confirmed from a second viewpoint: not alerting")
        elif kind == "room_checked":
            p(f"  cleared  {e['room']}")
        elif kind == "room_skipped":
            p(f"  skipped  {e['room']} (unreachable)")
        elif kind == "recovery":
            p(f"  recover  {e['action']} after {e['code']} (attempt {e['attempt']})")
        elif kind == "skill_failed":
            p(f"  failed   {e['skill']}: {e['code']} {e['message']}")
        elif kind == "waiting":
            p(f"  waiting  for {e['component']} ({e['code']}: {e['message']})")
        elif kind == "resumed":
            p(f"  resumed  {e['component']} back after {e['after_s']:.1f} s")
        elif kind == "outcome":
            room = f" in the {e['room']}" if e.get("room") else ""
            p(f"  OUTCOME  {e['outcome'].upper()}{room} {e.get('message') or ''}".rstrip())
    w = run.world
    p(
        f"Steps used {w.steps}/{ep.step_budget}, collisions {w.collisions}, "
        f"path {w.path_length:.1f} m, "
        f"verifier calls {w.verify_calls}, {run.ticks} ticks in {run.wall_s:.1f} s."
    )


def visit_order(run: EpisodeRun) -> list[str]:
    """Rooms in the order the robot set out to search them."""
    order: list[str] = []
    for e in run.runner_incident.timeline:
        if e["kind"] == "target" and e.get("room") and (not order or order[-1] != e["room"]):
            order.append(e["room"])
    return order


def search_order_note(run: EpisodeRun, cfg: AppConfig | None = None) -> str:
    """Why the robot searched in this order, when it is not the order of P(room | sound)."""
    order = visit_order(run)
    post = first_posterior(run) or {}
    by_p = [r for r, _ in sorted(post.items(), key=lambda kv: -kv[1])][: len(order)]
    if not order or order == by_p:
        return ""
    from robot_app.launch import inference_options

    expected_time = cfg is not None and inference_options(cfg).order == "expected_time"
    why = (
        "the next room is the one with the shortest expected time to find the person: "
        "its probability weighed against the time to drive there and search it, so a "
        "near, fairly likely room goes before a far, likelier one"
        if expected_time
        else "after each room is searched and found empty the posterior is updated, "
        "and the likeliest room of the new posterior is next"
    )
    return f"Searched {' → '.join(order)}, not in P order ({', '.join(by_p)}): {why}."


def draw(run: EpisodeRun, path: Path, posterior: dict[str, float] | None, note: str = "") -> Path:
    from sim_backend.drawing import draw_home

    w = run.world
    out = run.outcome
    title = f"{w.episode.id}: {out.outcome if out else 'no outcome'}"
    if out is not None and out.alert_room:
        title += f" in the {out.alert_room}"
    centroids = {r.id: r.centroid() for r in w.scene.rooms}
    visits = [(room, centroids[room]) for room in visit_order(run) if room in centroids]
    heard = next((e for e in run.runner_incident.timeline if e["kind"] == "heard"), None)
    sound = None
    if heard is not None and heard.get("direction") is not None:
        at = heard.get("at") or w.episode.start[:2]
        sound = (
            float(at[0]),
            float(at[1]),
            float(heard["direction"]),
            heard.get("direction_sigma"),
        )
    end = w.trajectory[-1] if w.trajectory else None
    fig = draw_home(
        w.scene,
        None,
        grid=w.grid,
        room_colors=posterior,
        trajectory=[(x, y) for x, y, _ in w.trajectory],
        source=w.episode.source.position,
        start=w.episode.start,
        title=title,
        color_label="P(room | sound), first inference",
        visits=visits,
        sound=sound,
        end=(float(end[0]), float(end[1]), float(end[2])) if end is not None else None,
    )
    if note:
        import textwrap

        fig.text(0.02, 0.01, textwrap.fill(note, 130), fontsize=7, va="bottom")
        fig.subplots_adjust(bottom=0.12)
    import io

    from interfaces.files import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight", metadata={"Software": None})
    atomic_write_bytes(path, buf.getvalue())
    return path


def first_posterior(run: EpisodeRun) -> dict[str, float] | None:
    for e in run.runner_incident.timeline:
        if e["kind"] == "posterior":
            rooms: dict[str, float] = e["rooms"]
            return rooms
    return None


def main(
    cfg: AppConfig,
    as_json: bool = False,
    out_dir: Path = Path("out"),
    negative: bool = False,
    scene: Scene | None = None,
    record: Path | None = None,
) -> int:
    scene = scene or load_scene(example_scene_path())
    episode = demo_episode(positive=not negative)
    t0 = time.perf_counter()
    if record is not None:
        from robot_app.recording import record_episode

        run = record_episode(scene, episode, cfg, record)
    else:
        run = run_episode(scene, episode, cfg)
    summary = summarise(run)
    picture = out_dir / f"{episode.id}.png"
    out_dir.mkdir(parents=True, exist_ok=True)
    note = search_order_note(run, cfg)
    draw(run, picture, first_posterior(run), note)
    summary["picture"] = str(picture)
    summary["search_order"] = visit_order(run)
    summary["total_s"] = round(time.perf_counter() - t0, 2)
    if as_json:
        print(json.dumps(summary))
    else:
        print_timeline(run)
        if note:
            print(note)
        print(f"Picture: {picture}")
        if record is not None:
            print(f"Recording: {record} (replay it with `home-emergency replay {record}`)")
    ok = summary["outcome"] == ("all_clear" if negative else "alert")
    return 0 if ok else 1


__all__ = ["main", "demo_episode"]
