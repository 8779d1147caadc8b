"""``home-emergency``: the command line.

    home-emergency demo [--json] [--negative]        a simulated fall, end to end
    home-emergency tree [--dot FILE] [--render F]    print or draw the tree (no Zenoh)
    home-emergency run  --scene S --episode E        the tree on the sim, in one or many processes
    home-emergency generate scenes|episodes ...      procedural homes, benchmark episodes
    home-emergency bench ...                         the HomeEmergency benchmark
    home-emergency monitor --connect EP [--web]      watch a robot; acknowledge its alerts
    home-emergency record --connect EP --out F.mcap  record a robot's Zenoh traffic
    home-emergency replay F.mcap --listen EP         play a recording back onto Zenoh
    home-emergency certs --out DIR                   CA, per-role certificates, mTLS configs
    home-emergency explore --scene S                 build the P-DSG by driving through the home
    home-emergency routine show                      the learned routine heatmap
    home-emergency forget [--older-than-days N]      delete the routine and acknowledged alerts
    home-emergency eval audio                        the listening path on held-out recordings
    home-emergency train audio                       rebuild the audio corpus and the sound model
    home-emergency sweep FILE.yaml                   a grid of benchmark runs, one table
    home-emergency train ppo|ffo --out DIR           train a learned baseline
    home-emergency eval audio                        sound-event detection figures
    home-emergency config check|reference|schemas    validate the config; document the formats
    home-emergency schemas [--check]                 the Zenoh payloads' JSON Schemas

User errors (a bad config, scene or episode file, an endpoint that does not
answer) print one line, ``home-emergency: error: …``, naming the file and
field or the endpoint, and exit non-zero (2 for usage), without a traceback.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any


def _config(args: argparse.Namespace) -> Any:
    # Imported here: the config pulls in every component's settings, which
    # `home-emergency --help` does not need.
    from robot_app.config import load_config, parse_overrides

    return load_config(args.config, parse_overrides(getattr(args, "set", None) or []))


def cmd_demo(args: argparse.Namespace) -> int:
    from robot_app import demo

    return demo.main(
        _config(args),
        as_json=args.json,
        out_dir=args.out,
        negative=args.negative,
        record=args.record,
    )


def cmd_tree(args: argparse.Namespace) -> int:
    import py_trees

    from behaviours.tree import create_root
    from interfaces.files import atomic_write_bytes
    from robot_app.errors import UserError

    cfg = _config(args)
    root = create_root(cfg.tree)
    print(
        py_trees.display.unicode_tree(root) if not args.ascii else py_trees.display.ascii_tree(root)
    )
    if args.dot:
        graph = py_trees.display.dot_tree(root)
        atomic_write_bytes(Path(args.dot), graph.to_string().encode())
        print(f"dot graph written to {args.dot}", file=sys.stderr)
    if args.render:
        fmt = Path(args.render).suffix.lower().lstrip(".")
        if fmt not in ("svg", "png"):
            raise UserError(f"--render {args.render}: expected a .svg or .png file name")
        graph = py_trees.display.dot_tree(root)
        try:
            data = graph.create(format=fmt)
        except FileNotFoundError:
            raise UserError(
                "--render: Graphviz's `dot` program is not installed (apt-get install graphviz)",
                code=1,
            ) from None
        atomic_write_bytes(Path(args.render), data if isinstance(data, bytes) else data.encode())
        print(f"tree drawn to {args.render}", file=sys.stderr)
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from robot_app import service

    return service.run_command(args, _config(args))


def cmd_monitor(args: argparse.Namespace) -> int:
    from robot_app import monitor

    _robot_id_from_config(args)
    return monitor.main(args)


def cmd_record(args: argparse.Namespace) -> int:
    from robot_app import recording

    _robot_id_from_config(args)
    return recording.record_main(args)


def cmd_replay(args: argparse.Namespace) -> int:
    from robot_app import recording

    return recording.replay_main(args)  # as the recorded robot unless --robot-id says


def _robot_id_from_config(args: argparse.Namespace) -> None:
    """Watching tools take the robot id from the config unless --robot-id names one."""
    if getattr(args, "robot_id", None) is None:
        args.robot_id = _config(args).robot.robot_id


def cmd_certs(args: argparse.Namespace) -> int:
    from robot_app import certs

    return certs.main(args)


def cmd_bench(args: argparse.Namespace) -> int:
    from robot_app.launch import run_episode
    from sim_backend.bench import runner as bench

    ours: Any = run_episode
    if args.record is not None:
        from robot_app.recording import RecordingRunner

        ours = RecordingRunner(args.record, args.record_episodes)
    return bench.main(args, _config(args), ours=ours)


def cmd_sweep(args: argparse.Namespace) -> int:
    from robot_app.launch import run_episode
    from sim_backend.bench import sweep

    return sweep.main(args, _config(args), ours=run_episode)


def cmd_train(args: argparse.Namespace) -> int:
    from sim_backend.learned.cli import run_train

    return run_train(args)


def cmd_explore(args: argparse.Namespace) -> int:
    from robot_app import explore

    return explore.main(args, _config(args))


def cmd_routine(args: argparse.Namespace) -> int:
    from robot_app import routine_cli

    return routine_cli.main(args, _config(args))


def cmd_forget(args: argparse.Namespace) -> int:
    from robot_app import forget_cli

    return forget_cli.main(args, _config(args))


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


# name: (one-line help, takes --config/--set). Only the command being run has its
# arguments added (and its module imported): `home-emergency --help` imports nothing heavy.
COMMANDS: dict[str, tuple[str, bool]] = {
    "demo": ("run one simulated emergency end to end over Zenoh", True),
    "tree": ("print or render the behaviour tree (no Zenoh needed)", True),
    "run": ("run the tree and its components (sim backend, or as a service)", True),
    "generate": ("generate procedural homes or benchmark episodes", False),
    "bench": ("run the HomeEmergency benchmark", True),
    "monitor": ("watch a robot live: terminal or web view; acknowledge alerts", True),
    "certs": ("make a CA, per-role certificates and mutual-TLS Zenoh configs", False),
    "record": ("record a robot's Zenoh traffic to an MCAP file", True),
    "replay": ("play an MCAP recording back onto Zenoh", False),
    "explore": ("build the P-DSG by exploring a home", True),
    "config": ("check the config; print its reference; write the file formats' JSON Schemas", True),
    "schemas": ("write (or --check) the JSON Schemas of every Zenoh payload", False),
    "routine": ("the person's learned routine", True),
    "forget": ("delete the learned routine and acknowledged alerts (with images)", True),
    "sweep": ("a grid of benchmark runs (agents, presets, noise, seeds) into one table", True),
    "train": ("train: `train audio` (sound model), `train ppo`, `train ffo` (baselines)", False),
    "eval": ("evaluations: `eval audio` (see --help of each)", False),
}


def _add_demo(d: argparse.ArgumentParser) -> None:
    d.add_argument(
        "--json", action="store_true", help="print one JSON object instead of the timeline"
    )
    d.add_argument(
        "--out", type=Path, default=Path("out"), help="where the picture goes (default out/)"
    )
    d.add_argument(
        "--negative", action="store_true", help="a box falls instead of a person: expect all clear"
    )
    d.add_argument(
        "--record", type=Path, metavar="FILE.mcap", help="also record the episode's Zenoh traffic"
    )
    d.set_defaults(func=cmd_demo)


def _add_tree(t: argparse.ArgumentParser) -> None:
    t.add_argument("--dot", type=Path, help="also write a Graphviz dot file")
    t.add_argument(
        "--render",
        type=Path,
        metavar="FILE.svg|FILE.png",
        help="draw the tree to an SVG or PNG (needs Graphviz's dot)",
    )
    t.add_argument("--ascii", action="store_true", help="plain ASCII instead of Unicode")
    t.set_defaults(func=cmd_tree)


def _add_run(r: argparse.ArgumentParser) -> None:
    from robot_app import service

    service.add_arguments(r)
    r.set_defaults(func=cmd_run)


def _add_bench(b: argparse.ArgumentParser) -> None:
    from sim_backend.bench import runner as bench_mod

    bench_mod.add_arguments(b)
    b.add_argument(
        "--record",
        type=Path,
        metavar="DIR",
        help="write one MCAP recording per chosen episode of 'ours' here (see --record-episodes)",
    )
    b.add_argument(
        "--record-episodes",
        default="",
        metavar="ID,ID",
        help="episode ids to record with --record (default: every episode)",
    )
    b.set_defaults(func=cmd_bench)


def _add_monitor(m: argparse.ArgumentParser) -> None:
    from robot_app import monitor as monitor_mod

    monitor_mod.add_arguments(m)
    m.set_defaults(func=cmd_monitor)


def _add_record(r: argparse.ArgumentParser) -> None:
    from robot_app import recording

    recording.add_record_arguments(r)
    r.set_defaults(func=cmd_record)


def _add_replay(r: argparse.ArgumentParser) -> None:
    from robot_app import recording

    recording.add_replay_arguments(r)
    r.set_defaults(func=cmd_replay)


def _add_explore(e: argparse.ArgumentParser) -> None:
    from robot_app import explore as explore_mod

    explore_mod.add_arguments(e)
    e.set_defaults(func=cmd_explore)


def _add_routine(ro: argparse.ArgumentParser) -> None:
    from robot_app import routine_cli

    routine_cli.add_arguments(ro)
    ro.set_defaults(func=cmd_routine)


def _add_forget(fo: argparse.ArgumentParser) -> None:
    from robot_app import forget_cli

    forget_cli.add_arguments(fo)
    fo.set_defaults(func=cmd_forget)


def _add_eval(ev: argparse.ArgumentParser) -> None:
    ev.add_argument("what", choices=["audio"])
    ev.add_argument("rest", nargs=argparse.REMAINDER)
    ev.set_defaults(func=cmd_eval)


def _add_certs(c: argparse.ArgumentParser) -> None:
    from robot_app import certs as certs_mod

    certs_mod.add_arguments(c)
    c.set_defaults(func=cmd_certs)


def _add_config(c: argparse.ArgumentParser) -> None:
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


def _add_schemas(sc: argparse.ArgumentParser) -> None:
    sc.add_argument(
        "--out", type=Path, default=Path("docs/schemas"), help="directory (default docs/schemas)"
    )
    sc.add_argument(
        "--check", action="store_true", help="only check the files there are up to date"
    )
    sc.set_defaults(func=cmd_schemas)


def _add_sweep(sw: argparse.ArgumentParser) -> None:
    sw.add_argument("file", type=Path, help="sweep file (YAML)")
    sw.add_argument("--out", type=Path, default=None, help="results folder (overrides the file's)")
    sw.add_argument(
        "--executor",
        default=None,
        help="local, dask-local or tcp://HOST:PORT (overrides the file's)",
    )
    sw.set_defaults(func=cmd_sweep)


def _add_train(tr: argparse.ArgumentParser) -> None:
    from sim_backend.learned.cli import add_train_arguments

    add_train_arguments(tr)
    tr.set_defaults(func=cmd_train)


_BUILDERS = {
    "schemas": _add_schemas,
    "sweep": _add_sweep,
    "train": _add_train,
    "config": _add_config,
    "certs": _add_certs,
    "demo": _add_demo,
    "tree": _add_tree,
    "run": _add_run,
    "bench": _add_bench,
    "monitor": _add_monitor,
    "record": _add_record,
    "replay": _add_replay,
    "explore": _add_explore,
    "routine": _add_routine,
    "forget": _add_forget,
    "eval": _add_eval,
}


def _chosen(argv: list[str]) -> str | None:
    """The subcommand named on the command line (the first word that is not an option)."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in COMMANDS else None
    return None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with ``argv``, only the command it names gets its arguments.

    Without ``argv`` every command is complete (documentation, tests).
    """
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
    chosen = _chosen(argv) if argv is not None else None
    for name, (help_text, takes_config) in COMMANDS.items():
        full = argv is None or name == chosen
        if name == "generate" and full:
            from sim_backend.episodegen import add_generate_parser

            add_generate_parser(sub)
            continue
        parents = [common] if takes_config else []
        cmd = sub.add_parser(name, parents=parents, help=help_text, description=help_text)
        if full:
            _BUILDERS[name](cmd)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(2, args.verbose)
    if getattr(args, "service", False) and not args.verbose:
        level = logging.INFO  # a service says what it does, in the journal
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    from interfaces.validation import DocumentError
    from robot_app.errors import UserError

    try:
        code: int = args.func(args)
        return code
    except (DocumentError, FileNotFoundError) as exc:
        # Every document error (config, scene, episode, P-DSG, triggers, traits) is one line.
        print(f"home-emergency: error: {exc}", file=sys.stderr)
        return 2
    except UserError as exc:
        print(f"home-emergency: error: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
