"""Options and argument types shared by the ``graspbench`` subcommands."""

from __future__ import annotations

import argparse
import math
import sys

DEFAULT_RUNS = "runs"
"""Default parent of run folders (git-ignored; results/ holds only reference tables)."""


def executor_of(args: argparse.Namespace):
    """The executor the ``--executor``, ``--workers`` and ``--ray-address`` options name."""
    from graspbench.parallel import Executor

    return Executor(kind=args.executor, workers=args.workers, ray_address=args.ray_address)


def add_executor_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--executor`` and ``--ray-address`` (``--workers`` is the command's own)."""
    parser.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="where the work runs: local processes (--workers) or a Ray cluster "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="with --executor ray: 'auto' or HOST:PORT of a running cluster; without it a "
        "local Ray instance with --workers CPUs is started",
    )


def planner_option(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` -> (key, value); the value is read as a TOML literal, else a string."""
    key, sep, raw = text.partition("=")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE with KEY a Python name, got '{text}'")
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    try:
        value = tomllib.loads(f"value = {raw}")["value"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def add_planner_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--model``, ``--selection``, ``--width-scale`` and ``--planner-option``.

    The first three are the learned planners' options; the repeatable ``--planner-option
    KEY=VALUE`` passes a keyword argument to any planner's constructor.
    """
    from pathlib import Path

    parser.add_argument("--model", type=Path, help="checkpoint for a learned planner")
    parser.add_argument(
        "--selection",
        choices=("peak", "sample"),
        help="learned planners: the peak of Q (default) or a pixel sampled in proportion to Q",
    )
    parser.add_argument(
        "--width-scale",
        type=positive_float,
        help="learned planners: open this many times the predicted width (default: the "
        "planner's, chosen on validation images: mlgsl 1.15, ggcnn2 2.0)",
    )
    parser.add_argument(
        "--planner-option",
        type=planner_option,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="keyword argument of the planner's constructor, repeatable (VALUE read as a "
        'TOML literal: 3, 0.5, true, "text"; else as text), e.g. --planner-option top=5',
    )


def planner_options(args: argparse.Namespace) -> dict:
    """The planner's constructor options from ``--planner-option``, ``--model`` and the like."""
    options: dict = dict(getattr(args, "planner_option", None) or [])
    if getattr(args, "model", None) is not None:
        options["model"] = str(args.model)
    if getattr(args, "selection", None) is not None:
        options["selection"] = args.selection
    if getattr(args, "width_scale", None) is not None:
        options["width_scale"] = args.width_scale
    return options


def names(text: str) -> list[str]:
    """A comma-separated list, empty items dropped."""
    return [name.strip() for name in text.split(",") if name.strip()]


def safe_name(name: str) -> str:
    """``name`` with every character but letters, digits, ``-`` and ``_`` replaced by ``_``."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def fraction(text: str) -> float:
    """An argument type: a number in [0, 1]."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{value} is not in [0, 1]")
    return value


def positive_float(text: str) -> float:
    """An argument type: a number above 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{value} is not positive")
    return value


def positive_floats(text: str) -> tuple[float, ...]:
    """An argument type: distinct finite numbers above 0, separated by commas; sorted."""
    values = tuple(positive_float(item) for item in names(text))
    if not values:
        raise argparse.ArgumentTypeError(f"'{text}' names no number")
    if not all(math.isfinite(value) for value in values):
        raise argparse.ArgumentTypeError(f"'{text}' names a number that is not finite")
    if len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"'{text}' names a number twice")
    return tuple(sorted(values))


def solver_residual(text: str) -> float:
    """An argument type: the solver's early-stopping threshold, in (0, 1) m/s."""
    value = positive_float(text)
    if not value < 1:
        raise argparse.ArgumentTypeError(f"{value} m/s is not below 1")
    return value


def planner_specs(text: str) -> list[tuple[str, dict]]:
    """An argument type: comma-separated ``NAME[:KEY=VALUE...]`` -> (name, options) pairs.

    NAME may itself hold a colon (``package.module:ClassName``): the pieces after it that
    hold ``=`` are the options.
    """
    specs = []
    for item in names(text):
        pieces = item.split(":")
        first_option = next((i for i, piece in enumerate(pieces) if "=" in piece), len(pieces))
        name = ":".join(pieces[:first_option])
        if not name:
            raise argparse.ArgumentTypeError(f"'{item}' names no planner")
        specs.append((name, dict(planner_option(piece) for piece in pieces[first_option:])))
    return specs


def positive(minimum: int):
    """An argument type: a whole number of at least ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"'{text}' is not a whole number") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} is below the minimum {minimum}")
        return value

    return parse


def epochs_or_off(text: str) -> int | None:
    """An argument type: a whole number of epochs, or 0 for none (a rule turned off)."""
    value = positive(0)(text)
    return value or None


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit status 2."""

    def error(self, message: str):  # noqa: D102
        self.exit(2, f"{self.prog}: error: {message}\n")


def add_workers(parser: argparse.ArgumentParser, default: int = 1, what: str = "") -> None:
    """Add ``--workers N`` (at least 1); ``what`` says what the workers run."""
    text = what or "worker processes, or Ray actors"
    parser.add_argument(
        "--workers", type=positive(1), default=default, help=f"{text} (default: %(default)s)"
    )


def add_resume_overwrite(parser: argparse.ArgumentParser, what: str) -> None:
    """Add ``--resume`` and ``--overwrite``, mutually exclusive, for an output of ``what``."""
    again = parser.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true", help=f"continue an interrupted {what}")
    again.add_argument("--overwrite", action="store_true", help=f"replace a {what} in --out")


def add_protocol_arguments(parser: argparse.ArgumentParser, clutter: bool = True) -> None:
    """Add ``--protocol`` and its overrides (``clutter`` False: no ``--rounds``)."""
    from graspbench.protocols.spec import protocol_names

    parser.add_argument(
        "--protocol",
        required=True,
        help=f"protocol: {', '.join(protocol_names())}, or a path to a .toml file",
    )
    parser.add_argument("--objects", metavar="SET|DIR", help="override the protocol's object set")
    parser.add_argument(
        "--trials", type=positive(1), help="isolated: override the attempts per object"
    )
    if clutter:
        parser.add_argument("--rounds", type=positive(1), help="clutter-type: override the rounds")
    parser.add_argument("--seed", type=positive(0), help="override the protocol's base seed")
    parser.add_argument(
        "--solver-residual",
        type=solver_residual,
        metavar="M_S",
        help="override the physics solver's early-stopping threshold (m/s; default: the "
        "protocol's, PyBullet's 1e-7); changes outcomes, see docs/performance.md",
    )


def protocol_from_args(args: argparse.Namespace):
    """The protocol named by ``--protocol``, with the overrides of ``add_protocol_arguments``.

    Raises:
        ProtocolError: An unknown protocol, or an override it cannot take.
    """
    from graspbench.protocols.spec import load_protocol

    return load_protocol(args.protocol).with_overrides(
        objects=args.objects,
        trials_per_object=args.trials,
        rounds=getattr(args, "rounds", None),
        seed=args.seed,
        solver_residual=args.solver_residual,
    )
