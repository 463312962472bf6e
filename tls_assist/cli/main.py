"""``tls-assist COMMAND``: a thin layer over the Python API. Exit status 0 = fine, 1 = some frame or file failed,
2 = usage error (bad arguments, config or model)."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Callable, Sequence

from tls_assist.errors import TlsAssistError

EXIT_OK, EXIT_FRAME_ERRORS, EXIT_USAGE = 0, 1, 2
#: a shell's status for a command stopped by SIGPIPE (128 + 13)
EXIT_BROKEN_PIPE = 141


def add_pipeline_options(parser: argparse.ArgumentParser) -> None:
    """The switches shared by ``run`` and ``replay``: config file, ablations and phrase bank."""
    group = parser.add_argument_group("pipeline (each also settable in the YAML config)")
    group.add_argument("--config", metavar="FILE", help="YAML config; see `tls-assist config --yaml` for all keys")
    group.add_argument("--no-relevance", action="store_true", help="lights.relevance=false: most confident light")
    group.add_argument("--no-validation", action="store_true", help="lights.validation=false: no temporal buffer")
    only = group.add_mutually_exclusive_group()
    only.add_argument("--tlr-only", action="store_true", help="signs.enabled=false: traffic lights only")
    only.add_argument("--tsr-only", action="store_true", help="lights.enabled=false: traffic signs only")
    group.add_argument("--phrases", choices=["paper", "lmdrive"], help="messages.phrases: which phrase bank")
    group.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="any config key, e.g. --set signs.min_height_px=12, or one key of a mapping, e.g. --set "
                            "detection.light_conf.red=0.3 (repeatable; value read as YAML)")


def pipeline_overrides(args: argparse.Namespace) -> dict:
    import yaml

    from tls_assist.errors import ConfigError

    overrides: dict = {}
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set needs KEY=VALUE, got {item!r}")
        try:
            overrides[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set {key}: value {value!r} is not valid YAML ({exc})") from None
    if args.no_relevance:
        overrides["lights.relevance"] = False
    if args.no_validation:
        overrides["lights.validation"] = False
    if args.tlr_only:
        overrides["signs.enabled"] = False
    if args.tsr_only:
        overrides["lights.enabled"] = False
    if args.phrases:
        overrides["messages.phrases"] = args.phrases
    return overrides


# command -> (module:function taking argv and returning the exit status, one-line help); imported on use only,
# so one command's optional dependencies never slow down or break another
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("tls_assist.cli.run_cmd:run_main", "run the pipeline on images, folders of frames or videos"),
    "replay": ("tls_assist.cli.run_cmd:replay_main", "run stages 3-7 on recorded detections (JSONL)"),
    "config": ("tls_assist.cli.config_cmd:main", "print the default config (YAML) or its parameter table"),
    "bench": ("tls_assist.benchmark.cli:main", "speed of the whole pipeline on the three-view rig, vs the paper's models"),
    "eval": ("tls_assist.evaluation.cli:main", "detector metrics, size buckets, latency and targets on a YOLO dataset"),
    "report": ("tls_assist.report.cli:main", "tables from CARLA leaderboard result files"),
    "sim": ("tls_assist.sim.cli:main", "closed-loop test bed on MetaDrive: setup, routes, run, bench"),
    "serve": ("tls_assist.integrations.service:serve_main", "local service for agents in other Python environments"),
    "train": ("tls_assist.training.train:main", "build the dataset and train a detector (needs the [train] extra)"),
    "train-classifier": ("tls_assist.training.crop_classifier:main",
                         "train the sign crop classifier, the second stage after the detector (needs [train])"),
    "quantize": ("tls_assist.training.quantize:main", "speed up an exported model: last-axis DFL softmax + static int8"),
}


def _handler(name: str) -> Callable[[Sequence[str]], int]:
    import importlib

    module, function = COMMANDS[name][0].split(":")
    return getattr(importlib.import_module(module), function)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = COMMANDS
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in commands:
        width = max(map(len, commands))
        lines = [f"  {name:<{width}}  {text}" for name, (_, text) in commands.items()]
        print("usage: tls-assist COMMAND [options]   (tls-assist COMMAND --help for its options)\n\ncommands:\n"
              + "\n".join(lines), file=sys.stderr if argv and argv[0] not in ("-h", "--help") else sys.stdout)
        if argv and argv[0] not in ("-h", "--help"):
            print(f"tls-assist: error: unknown command {argv[0]!r}", file=sys.stderr)
            return EXIT_USAGE
        return EXIT_OK if argv else EXIT_USAGE
    return run_command(f"tls-assist {argv[0]}", lambda args: _handler(argv[0])(args), argv[1:])


def run_command(prog: str, handler: Callable[[Sequence[str]], int], argv: Sequence[str]) -> int:
    """``handler(argv)``'s exit status, a user's mistake (``TlsAssistError``) as one line ``PROG: error: ...`` and
    status 2, never a traceback; also for the commands outside ``tls-assist`` (``python -m tls_assist.training``)."""
    try:
        status = handler(argv)
        sys.stdout.flush()  # here, where a failed write can still be reported, not at interpreter exit
        return status
    except SystemExit as exc:  # argparse: --help (0) or a usage error it already printed (2)
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    except TlsAssistError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        # the reader went away (`tls-assist run ... | head`): stop quietly, as Unix tools do, and keep Python from
        # complaining again when it flushes stdout at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except OSError as exc:  # a write that failed: disk full, a device, a folder that went away
        where = f" {exc.filename}" if exc.filename else " the output"
        print(f"{prog}: error: cannot write{where}: {exc.strerror or exc}; what was written before is kept",
              file=sys.stderr)
        return EXIT_FRAME_ERRORS
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
