"""The ``ula`` command: thin wrappers over the library's stages.

    ula run ENV --out DIR [--seed N] [--preset NAME|FILE] [--FIELD.PATH VALUE ...]   all stages, DIR/results.json
    ula pretrain ENV --out DIR ...                           SAC on the intrinsic reward (resumes)
    ula rollout ENV --out DIR [--policy ours|random] ...     dataset + coverage histogram
    ula train ENV --out DIR [--policy ours|random] ...       autoencoder -> DIR/decoders/<policy>.pt
    ula eval ENV --decoder FILE [--human H] [--eval.FIELD V] ... simulated human on unseen placements
    ula demos ENV --kind teleop|kinesthetic --out DIR ...   scripted demonstrations -> DIR/datasets/<kind>[_sigma].h5
    ula teleop ENV [--decoder FILE] [--mode end-effector] ... drive the arm, gamepad or keys (docs/teleop.md)
    ula study metrics LOG...                                 user-study metrics of teleop session logs
    ula study analyze DIR [--likert CSV] [--out DIR]         a study's within-subject tests and report
    ula study run ENV --out DIR [--participants N] ...       the simulated user study (both conditions), report
    ula reproduce --preset quick|budget|full --out DIR [--ray [ADDRESS]] ...  the paper's comparison, report.md
    ula export DECODER.pt|RUN_DIR [--out DIR]                decoders as ONNX graphs for the robot side
    ula export DATASET.h5|RUN_DIR --datasets [--out DIR]     datasets as LeRobotDatasets (v3.0)

Errors print one line (``ula: error: ...``) and exit with status 2; no traceback.
"""

from __future__ import annotations

import argparse
import hashlib
import signal
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from ula.arguments import apply_config_flags, count, finite_float, is_config_flag, seed, writable_dir
from ula.errors import ConfigError, UlaError
from ula.files import run_lock

if TYPE_CHECKING:
    from ula.config import RunConfig

STAGES = ("run", "pretrain", "rollout", "train", "eval")
"""Commands that take a preset, and so config-field flags."""
DATASET_SUFFIXES = (".h5", ".hdf5")
"""File endings `ula export` reads as datasets (any other file is a decoder)."""


class _DefaultsFormatter(argparse.HelpFormatter):
    """Help that ends each option's text with its default (unless the text already names it)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if (not action.option_strings or action.default is None or action.default is False
                or action.default is argparse.SUPPRESS or action.default == [] or "(default" in text
                or "default:" in text.lower()):
            return action.help
        return f"{text} (default: %(default)s)".strip()


class _Parser(argparse.ArgumentParser):
    """argparse whose usage errors are one ``ula: error:`` line and exit status 2, like every other error, and whose
    help gives every option's default."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _DefaultsFormatter)
        super().__init__(*args, **kwargs)

    def add_argument(self, *args: Any, **kwargs: Any) -> argparse.Action:
        if kwargs.get("help") is None and kwargs.get("default") is not None and kwargs.get("default") is not False:
            kwargs["help"] = " "  # an option without text still shows its default
        return super().add_argument(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"ula: error: {message} (see `{self.prog} --help`)\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ula", description="Unsupervised latent actions for assistive teleoperation.")
    sub = parser.add_subparsers(dest="command", required=True)

    def stage(name: str, help_: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_, epilog="Any config field of the preset can be set with a flag, e.g. "
                           "--pretrain.sac.n-steps 3 --rollout.n-pairs 20000; --config-help lists every field with "
                           "its documentation and its value in the preset.")
        p.add_argument("env", help="environment name (e.g. opening)")
        p.add_argument("--out", type=Path, default=None, help="run directory (default: runs/ENV)")
        p.add_argument("--seed", type=seed, default=0, help="seed of every stage")
        p.add_argument("--preset", default="default", help="preset name: default, serial, quick, reproduce, or a JSON file")
        return p

    stage("run", "pre-train, roll out, train and evaluate (ours and the random-policy ablation)")
    stage("pretrain", "SAC on the intrinsic reward; resumes from the latest checkpoint")
    for name, help_ in (("rollout", "collect a dataset and print its coverage"), ("train", "train a decoder")):
        p = stage(name, help_)
        p.add_argument("--policy", choices=("ours", "random"), default="ours", help="which policy's data")
        p.add_argument("--force", action="store_true", help="redo even if the output exists")
    p = stage("eval", "evaluate a decoder with the simulated human")
    p.add_argument("--decoder", type=Path, required=True, help="decoder file (.pt)")
    p.add_argument("--workers", type=count, default=None,
                   help="processes the episodes are shared among (default: every core; results do not depend on it)")
    p.add_argument("--human", choices=("preset", "greedy", "two-stroke", "person"), default="preset",
                   help="who drives: the preset's simulated human, the paper's greedy one (the best held input), the "
                        "two-stroke one (also two held inputs in a row), both planning with the simulator; or the "
                        "person-like user (5 minutes of practice, then no simulator: ula.person)")
    p = sub.add_parser("reproduce", help="every environment x method x seed of the paper's comparison, then a report")
    p.add_argument("--preset", choices=("quick", "budget", "full"), default="quick",
                   help="quick (smoke), budget (a fifth of the SAC budget: 2 h on 2 cores) or full (as `ula run`)")
    p.add_argument("--out", type=Path, default=Path("runs/reproduce"), help="output directory (resumes)")
    p.add_argument("--envs", default=None, help="comma-separated subset of the environments")
    p.add_argument("--methods", default=None, help="comma-separated subset of the methods")
    p.add_argument("--seeds", type=count, default=None, help="number of seeds (0..N-1)")
    p.add_argument("--demo-noise", choices=("execution", "labels"), default=None,
                   help="where the Teleop noise enters: the executed motion (the paper's) or the recorded actions")
    p.add_argument("--jobs", type=count, default=None,
                   help="tasks at a time (default: one per core, or per CPU of the Ray cluster)")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run the tasks on Ray: a local instance, or the cluster at ADDRESS ('auto': this machine's); "
                        "needs pip install -e \".[ray]\"")
    p.add_argument("--unit", action="append", default=None, metavar="ENV:SEED",
                   help="compute only this (environment, seed) unit: its pre-trainings, demonstrations and cells "
                        "(repeatable; default: every unit of the grid); the report covers the grid")
    p.add_argument("--collect", type=Path, default=None, metavar="DIR",
                   help="compute nothing: copy the small files of each finished unit of --out (results, decoders, "
                        "stamps, unit.json) into DIR/ENV_sSEED/, to commit")
    p.add_argument("--from", dest="units_from", type=Path, default=None, metavar="DIR",
                   help="first copy the collected units in DIR (from --collect) into --out: their cells are done there")
    p.add_argument("--report-only", action="store_true",
                   help="compute nothing: write the report of the cells done in --out")
    p = sub.add_parser("demos", help="scripted Teleop / Kinesthetic demonstrations and their coverage")
    p.add_argument("env", help="environment name (e.g. opening)")
    p.add_argument("--kind", choices=("teleop", "kinesthetic"), required=True, help="demonstrator")
    p.add_argument("--sigma", type=finite_float(0.0), default=0.0, help="std of Gaussian action noise, rad/s (0, 0.01, 0.1)")
    p.add_argument("--pairs", type=count, default=None, help="state-action pairs (default: the paper's size)")
    p.add_argument("--seed", type=seed, default=0, help="seed of participants, placements, goals and noise")
    p.add_argument("--out", type=Path, default=None, help="run directory (default: runs/ENV)")
    p = sub.add_parser("export", help="decoders as ONNX graphs (normalisation, deadband and limits included), or "
                       "datasets as LeRobotDatasets")
    p.add_argument("source", type=Path, help="a decoder file (.pt), a dataset file (.h5), or a run directory (every "
                   "DIR/decoders/*.pt; with --datasets every DIR/datasets/*.h5)")
    p.add_argument("--datasets", action="store_true",
                   help="export the run directory's datasets (rollouts and demonstrations) as LeRobotDatasets "
                        "(v3.0) instead of its decoders; needs pip install -e \".[lerobot]\"")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default: the file's directory, or RUN_DIR/export)")
    from ula.study import cli as study_cli
    from ula.teleop import cli as teleop_cli

    teleop_cli.add_parsers(sub)
    study_cli.add_parsers(sub)
    return parser


def _dispatch(args: argparse.Namespace) -> int:
    from ula import envs
    from ula.config import load_preset

    if args.command == "teleop":
        from ula.teleop import cli as teleop_cli

        return teleop_cli.dispatch(args)
    if args.command == "study":
        from ula.study import cli as study_cli

        return study_cli.dispatch(args)
    if args.command == "reproduce":
        from ula.experiments import cells, preset, reproduce
        from ula.experiments.reproduce import collect

        def split(value: str | None) -> tuple[str, ...] | None:
            return None if value is None else tuple(x.strip() for x in value.split(",") if x.strip())

        grid = preset(args.preset, envs=split(args.envs), methods=split(args.methods), seeds=args.seeds,
                      demo_noise=args.demo_noise)
        units = None if args.unit is None else [cells.parse_unit(u) for a in args.unit for u in split(a) or [a]]
        cells.check_units(grid, units)
        if args.collect is not None:
            if not args.out.is_dir():
                raise ConfigError(f"--out {args.out} is not a directory; name the output directory to collect from")
            dest = writable_dir(args.collect, "--collect")  # no lock file in it: it is to be committed
            with run_lock(args.out):
                collected = collect(grid, args.out, dest, units)
            return 1 if units is not None and len(collected) < len(set(units)) else 0
        out = writable_dir(args.out)
        with run_lock(out):
            summary = reproduce(grid, out, jobs=args.jobs, ray=args.ray, units=units, merge_from=args.units_from,
                                compute=not args.report_only)
        return 1 if summary["failed"] or summary["blocked"] else 0
    if args.command == "export":
        return _export(args)
    envs.env_id(args.env)  # unknown env: one clear error before any work
    if args.out is None:
        args.out = Path("runs") / Path(args.env).name
    if args.command == "demos":
        return _demos(args)
    config = load_preset(args.preset, args.env, args.seed)
    preset = args.preset
    if args.config_flags:
        try:
            config = apply_config_flags(config, args.config_flags, prog=f"ula {args.command} {args.env}")
        except SystemExit as exc:  # --config-help printed the fields
            return int(exc.code or 0)
        if config.pretrain.env != args.env:
            raise ConfigError(f"the environment is the ENV argument ('{args.env}'), not --pretrain.env")
        preset = f"{args.preset} {' '.join(args.config_flags)}"
    out: Path = writable_dir(args.out)  # after every check of the settings: a refused run leaves nothing
    with run_lock(out):
        return _stage(args, config, preset, out)


def _stage(args: argparse.Namespace, config: RunConfig, preset: str, out: Path) -> int:
    """Run one of :data:`STAGES` into ``out`` (held by this process)."""
    import dataclasses

    from ula import pipeline, provenance
    from ula.config import to_dict
    from ula.files import write_json_atomic
    from ula.processes import available_cores

    if args.command == "run":
        from ula.config import SMOKE_TESTS, base_of

        pipeline.run(config, out, preset=preset, smoke_test=base_of(args.preset) in SMOKE_TESTS)
    elif args.command == "pretrain":
        pipeline.pretrain(config, out)
    elif args.command == "rollout":
        pipeline.rollout(config, out, args.policy, force=args.force)
    elif args.command == "train":
        print(pipeline.train(config, out, args.policy, force=args.force))
    elif args.command == "eval":
        ecfg = config.eval  # the placements: --eval.placement-seed, --eval.n-placements
        human = args.human
        if human in ("greedy", "two-stroke"):
            from ula.experiments.cells import humans

            ecfg = dataclasses.replace(ecfg, human=humans(config)[human])
        path = out / _eval_name(args.decoder, ecfg.placement_seed, "" if human == "preset" else human)
        if human == "person":
            from ula import decoders, envs, person

            result = person.evaluate(args.env, decoders.load(args.decoder, env_id=envs.env_id(args.env)), ecfg,
                                     config.person)
        else:
            result = pipeline.evaluate_decoder(args.env, args.decoder, ecfg,
                                               workers=args.workers or available_cores())
        record = to_dict(config.person) if human == "person" else None
        write_json_atomic(path, {"decoder": str(args.decoder), "preset": preset, "eval": to_dict(ecfg),
                                 "human": human, "person": record, "machine": provenance.machine(), **result})
        print(f"{pipeline.error_summary(args.env, result)} over {result['n']} episodes -> {path}")
    return 0


def _eval_name(decoder: Path, placement_seed: int, human: str = "") -> str:
    """The file name of ``ula eval``'s result: ``eval_<decoder stem>_<seed>[_<human>].json``, the stem cut to 80
    characters and a hash of the whole stem added where it is longer, so that a long decoder name cannot make the
    result unwritable after the whole evaluation."""
    stem = decoder.stem
    if len(stem.encode("utf-8", "surrogateescape")) > 80:
        digest = hashlib.sha256(stem.encode("utf-8", "surrogateescape")).hexdigest()[:12]
        stem = f"{stem.encode('utf-8', 'surrogateescape')[:80].decode('utf-8', 'ignore')}-{digest}"
    return f"eval_{stem}_{placement_seed}{'_' + human if human else ''}.json"


def _demos(args: argparse.Namespace) -> int:
    from ula import data, demos, pipeline

    n = args.pairs if args.pairs is not None else demos.DEFAULT_PAIRS[args.kind]
    out = writable_dir(args.out)
    with run_lock(out):
        dataset = demos.collect_demos(args.env, args.kind, n, seed=args.seed, sigma=args.sigma)
        path = dataset.save(out / "datasets" / demos.dataset_name(args.kind, args.sigma))
    cov = data.coverage(dataset, pipeline.coverage_edges(args.env))
    print(f"dataset {path} ({args.kind}, sigma {args.sigma:g}):\n{data.format_coverage(cov)}")
    return 0


def _export(args: argparse.Namespace) -> int:
    from ula import latent, onnx_decoder
    from ula.errors import ArtifactError

    source: Path = args.source
    if args.datasets or source.suffix in DATASET_SUFFIXES:
        return _export_datasets(source, args.out)
    if source.is_dir():
        files = sorted((source / "decoders").glob("*.pt"))
        if not files:
            raise ArtifactError(f"{source} holds no decoders (expected {source / 'decoders'}/*.pt)")
        out = args.out or source / "export"
    else:
        files, out = [source], args.out or source.parent
    decoders = [latent.Decoder.load(f) for f in files]  # every file checked before anything is written
    writable_dir(_not_in_package(out, args.out is None))
    for path, decoder in zip(files, decoders):
        target = out / f"{path.stem}.onnx"
        check = onnx_decoder.export(decoder, target, source=path)
        print(f"{target} ({decoder.env_id}, latent {decoder.latent_dim}): equal to {path} within "
              f"{check['max_abs_diff']:.1g} rad/s on {check['inputs']} random inputs")
    return 0


def _not_in_package(out: Path, default: bool) -> Path:
    """``out``, unless it is the default output folder and lies inside the installed ula package (exporting a
    decoder that ships with ula): an export is never written among the package's own files."""
    import ula

    package = Path(ula.__file__).resolve().parent
    if default and out.resolve().is_relative_to(package):
        raise ConfigError(f"{out} is inside the installed ula package; name the export's folder with --out")
    return out


def _export_datasets(source: Path, out: Path | None) -> int:
    from ula import lerobot_dataset
    from ula.demos import DemoDataset
    from ula.errors import ArtifactError

    default = out is None

    if source.is_dir():
        files = sorted((source / "datasets").glob("*.h5"))
        if not files:
            raise ArtifactError(f"{source} holds no datasets (expected {source / 'datasets'}/*.h5)")
        out = out or source / "export"
    elif source.suffix not in DATASET_SUFFIXES:
        raise ArtifactError(f"--datasets exports a run directory or a dataset file (.h5), not {source}")
    else:
        files, out = [source], out or source.parent
    for path in files:  # every file checked before anything is written
        DemoDataset.load(path)
    writable_dir(_not_in_package(out, default))
    lerobot_dataset.library()  # and the optional extra
    for path in files:
        target = lerobot_dataset.export_dataset(path, out)
        print(f"{target} (LeRobotDataset v3.0) from {path}")
    return 0


class _Stopped(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is: the stages stop their workers and keep what finished."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise _Stopped


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``ula`` console script."""
    for stream in (sys.stdout, sys.stderr):  # a path of non-UTF-8 bytes is printed escaped, never a traceback
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")
    parser = _parser()
    try:
        args, extra = parser.parse_known_args(argv)
        args.config_flags = ["--help" if a == "--config-help" else a for a in extra]
        if extra and (args.command not in STAGES or not all(
                is_config_flag(a) or a == "--config-help" for a in extra if a.startswith("--"))):
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
    except SystemExit as exc:  # --help (status 0), or a usage error already printed as one line (status 2)
        return int(exc.code or 0)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return _dispatch(args)
    except UlaError as exc:
        print(f"ula: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the disk filled up, a directory went read-only: finished files are whole (atomic writes)
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"ula: error: {where}{exc.strerror or exc}; free space or fix permissions, then run again (finished "
              "stages are kept)", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        stopped = isinstance(exc, _Stopped)
        print(f"ula: {'stopped (SIGTERM)' if stopped else 'interrupted'}; finished stages and the latest checkpoint "
              "are kept", file=sys.stderr)
        return 143 if stopped else 130


if __name__ == "__main__":
    sys.exit(main())
