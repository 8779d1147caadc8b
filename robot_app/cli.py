"""``home-emergency``: the command line.

    home-emergency demo [--json] [--negative]        a simulated fall, end to end
    home-emergency tree [--dot FILE]                 render the tree (no Zenoh)
    home-emergency run  --scene S --episode E        the tree on the sim, in one or many processes
    home-emergency generate scenes|episodes ...      procedural homes, benchmark episodes
    home-emergency bench ...                         the HomeEmergency benchmark
    home-emergency monitor                           watch a robot; acknowledge its alerts
    home-emergency certs --out DIR                   CA, per-role certificates, mTLS configs
    home-emergency explore --scene S                 build the P-DSG by driving through the home
    home-emergency routine show                      the learned routine heatmap
    home-emergency eval audio                        sound-event detection figures

User errors (a bad config, scene or episode file) print one line naming the
file and field and exit with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

from robot_app.config import ConfigError, load_config


def _config(args: argparse.Namespace) -> Any:
    overrides = {}
    for item in getattr(args, "set", None) or []:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. tree.leg_steps=8")
        key, value = item.split("=", 1)
        import yaml

        overrides[key] = yaml.safe_load(value)
    return load_config(args.config, overrides)


def cmd_demo(args: argparse.Namespace) -> int:
    from robot_app import demo

    return demo.main(_config(args), as_json=args.json, out_dir=args.out, negative=args.negative)


def cmd_tree(args: argparse.Namespace) -> int:
    import py_trees

    from behaviours.tree import create_root

    cfg = _config(args)
    root = create_root(cfg.tree)
    print(
        py_trees.display.unicode_tree(root) if not args.ascii else py_trees.display.ascii_tree(root)
    )
    if args.dot:
        graph = py_trees.display.dot_tree(root)
        Path(args.dot).write_text(graph.to_string(), encoding="utf-8")
        print(f"dot graph written to {args.dot}", file=sys.stderr)
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from robot_app import service

    return service.run_command(args, _config(args))


def cmd_monitor(args: argparse.Namespace) -> int:
    from robot_app import monitor

    return monitor.main(args)


def cmd_certs(args: argparse.Namespace) -> int:
    from robot_app import certs

    return certs.main(args)


def cmd_bench(args: argparse.Namespace) -> int:
    from robot_app.launch import run_episode
    from sim_backend.bench import runner as bench

    return bench.main(args, _config(args), ours=run_episode)


def cmd_explore(args: argparse.Namespace) -> int:
    from robot_app import explore

    return explore.main(args, _config(args))


def cmd_routine(args: argparse.Namespace) -> int:
    from robot_app import routine_cli

    return routine_cli.main(args, _config(args))


def cmd_eval(args: argparse.Namespace) -> int:
    from sim_backend.bench import eval_audio

    return eval_audio.main(args.rest)


def cmd_schemas(args: argparse.Namespace) -> int:
    from interfaces import schemas

    if args.check:
        stale = schemas.stale(args.out)
        if stale:
            print(
                f"home-emergency: {args.out}: out of date: {', '.join(stale)} "
                f"(run: home-emergency schemas --out {args.out})",
                file=sys.stderr,
            )
            return 1
        print(f"{args.out}: {len(schemas.documents())} schemas up to date")
        return 0
    paths = schemas.write(args.out)
    print(f"wrote {len(paths)} JSON Schemas to {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="home-emergency",
        description="A home robot that finds and reports emergencies by sound.",
    )
    p.add_argument(
        "-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)"
    )
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--config",
        type=Path,
        default=None,
        help="robot config YAML (default: the shipped config/robot.yaml)",
    )
    common.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a config value, e.g. --set tree.leg_steps=8",
    )
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser(
        "demo", parents=[common], help="run one simulated emergency end to end over Zenoh"
    )
    d.add_argument(
        "--json", action="store_true", help="print one JSON object instead of the timeline"
    )
    d.add_argument(
        "--out", type=Path, default=Path("out"), help="where the picture goes (default out/)"
    )
    d.add_argument(
        "--negative", action="store_true", help="a box falls instead of a person: expect all clear"
    )
    d.set_defaults(func=cmd_demo)

    t = sub.add_parser("tree", parents=[common], help="render the behaviour tree (no Zenoh needed)")
    t.add_argument("--dot", type=Path, help="also write a Graphviz dot file")
    t.add_argument("--ascii", action="store_true", help="plain ASCII instead of Unicode")
    t.set_defaults(func=cmd_tree)

    r = sub.add_parser(
        "run",
        parents=[common],
        help="run the tree and its components (sim backend, or as a service)",
    )
    from robot_app import service

    service.add_arguments(r)
    r.set_defaults(func=cmd_run)

    from sim_backend.episodegen import add_generate_parser

    add_generate_parser(sub)

    b = sub.add_parser("bench", parents=[common], help="run the HomeEmergency benchmark")
    from sim_backend.bench import runner as bench_mod

    bench_mod.add_arguments(b)
    b.set_defaults(func=cmd_bench)

    m = sub.add_parser("monitor", help="watch a robot over Zenoh; acknowledge its alerts")
    from robot_app import monitor as monitor_mod

    monitor_mod.add_arguments(m)
    m.set_defaults(func=cmd_monitor)

    c = sub.add_parser(
        "certs", help="make a CA, per-role certificates and mutual-TLS Zenoh configs"
    )
    from robot_app import certs as certs_mod

    certs_mod.add_arguments(c)
    c.set_defaults(func=cmd_certs)

    e = sub.add_parser("explore", parents=[common], help="build the P-DSG by exploring a home")
    from robot_app import explore as explore_mod

    explore_mod.add_arguments(e)
    e.set_defaults(func=cmd_explore)

    ro = sub.add_parser("routine", parents=[common], help="the person's learned routine")
    from robot_app import routine_cli

    routine_cli.add_arguments(ro)
    ro.set_defaults(func=cmd_routine)

    sc = sub.add_parser("schemas", help="write the JSON Schemas of every Zenoh payload")
    sc.add_argument(
        "--out", type=Path, default=Path("docs/schemas"), help="directory (default docs/schemas)"
    )
    sc.add_argument(
        "--check", action="store_true", help="only check the files there are up to date"
    )
    sc.set_defaults(func=cmd_schemas)

    ev = sub.add_parser("eval", help="evaluations: `eval audio` (see --help of each)")
    ev.add_argument("what", choices=["audio"])
    ev.add_argument("rest", nargs=argparse.REMAINDER)
    ev.set_defaults(func=cmd_eval)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(2, args.verbose)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    from sim_backend.episode import EpisodeError
    from sim_backend.scene import SceneError

    try:
        code: int = args.func(args)
        return code
    except (ConfigError, SceneError, EpisodeError, FileNotFoundError) as exc:
        print(f"home-emergency: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
