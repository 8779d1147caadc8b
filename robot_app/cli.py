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
    home-emergency config check|reference|schemas    validate the config; document the formats

User errors (a bad config, scene or episode file) print one line naming the
file and field and exit with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

from interfaces.validation import DocumentError
from robot_app.config import load_config, parse_overrides


def _config(args: argparse.Namespace) -> Any:
    return load_config(args.config, parse_overrides(getattr(args, "set", None) or []))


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


def cmd_config(args: argparse.Namespace) -> int:
    from robot_app import reference

    if args.what == "reference":
        sys.stdout.write(reference.config_reference())
    elif args.what == "schemas":
        for path in reference.write_schemas(args.out):
            print(path)
    else:  # check: load and validate, print nothing else
        _config(args)
        print(f"{args.config or 'config/robot.yaml'}: ok")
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

    c = sub.add_parser(
        "config",
        parents=[common],
        help="check the config; print its reference; write the file formats' JSON Schemas",
    )
    c.add_argument(
        "what",
        choices=["check", "reference", "schemas"],
        help="check: validate --config/--set; reference: every key (Markdown); "
        "schemas: JSON Schemas of the file formats",
    )
    c.add_argument(
        "--out", type=Path, default=Path("docs/schemas"), help="schemas: the folder to write"
    )
    c.set_defaults(func=cmd_config)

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
    try:
        code: int = args.func(args)
        return code
    except (DocumentError, FileNotFoundError) as exc:
        # Every document error (config, scene, episode, P-DSG, triggers, traits) is one line.
        print(f"home-emergency: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
