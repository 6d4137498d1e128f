"""Command-line options declared once: from a settings dataclass and its field docstrings.

A command lists the fields of its settings dataclass (``TrainArgs``, ``DatasetOptions``)
that it exposes; each becomes ``--field-name`` with the field's type, its default and the
first sentence of its entry in the class's ``Attributes:`` docstring section as help, so
the docstring is the CLI help and the dataclass the one place a default lives. A bool field
that defaults to True becomes ``--no-field-name``. ``Flag`` overrides what a field cannot
say itself (choices, a bound, another spelling).
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import types
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from graspbench.cli.options import positive

ATTRIBUTE_LINE = re.compile(r"^\s{8}(\w+): (.*)$")
"""A field's first docstring line under ``Attributes:`` (Google style, 8 spaces in)."""
CONTINUATION = re.compile(r"^\s{12}(\S.*)$")


@dataclass(frozen=True)
class Flag:
    """What a field's option needs beyond its type, default and docstring.

    Attributes:
        name: The option's spelling, if not ``--field-name``.
        choices: Allowed values.
        type: Parser of the value (default: from the field's annotation; ints must be at
            least ``minimum``).
        minimum: Smallest allowed int (when ``type`` is not given).
        help: Help text instead of the docstring's first sentence.
        metavar: The value's name in the usage line.
        required: The option must be given (the dataclass has no default, or it is a
            placeholder).
    """

    name: str | None = None
    choices: Sequence[str] | None = None
    type: Callable[[str], Any] | None = None
    minimum: int = 1
    help: str | None = None
    metavar: str | None = None
    required: bool = False


def field_docs(cls: type) -> dict[str, str]:
    """Each field's docstring entry (its ``Attributes:`` text, lines joined)."""
    docs: dict[str, str] = {}
    current = None
    inside = False
    for line in (cls.__doc__ or "").splitlines():
        if line.strip() == "Attributes:":
            inside = True
            continue
        if not inside:
            continue
        match = ATTRIBUTE_LINE.match(line)
        if match:
            current = match.group(1)
            docs[current] = match.group(2).strip()
            continue
        more = CONTINUATION.match(line)
        if more and current:
            docs[current] += " " + more.group(1).strip()
        elif line.strip():
            current = None
    return docs


def first_sentence(text: str) -> str:
    """The text up to its first full stop (or all of it), without double backquotes."""
    head, _, _ = text.replace("``", "").partition(". ")
    return head.rstrip(".")


def _base_type(annotation: Any) -> Any:
    """``int | None`` -> int; other annotations unchanged."""
    if isinstance(annotation, types.UnionType) or typing.get_origin(annotation) is typing.Union:
        options = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(options) == 1:
            return options[0]
    return annotation


def add_fields(
    parser: argparse.ArgumentParser,
    cls: type,
    names: Sequence[str],
    flags: dict[str, Flag] | None = None,
    defaults: Any = None,
) -> None:
    """Add one option per named field of the dataclass ``cls``.

    Args:
        parser: The command's parser.
        cls: The settings dataclass.
        names: Its fields to expose, in the order of the help.
        flags: Per field, what its option needs beyond the field.
        defaults: An instance whose values are the defaults (for classes with required
            fields); default: ``cls()``.
    """
    flags = flags or {}
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls)}
    defaults = defaults if defaults is not None else cls()
    for name in names:
        if name not in known:
            raise ValueError(f"{cls.__name__} has no field '{name}'")
        flag = flags.get(name, Flag())
        kind = _base_type(hints[name])
        default = getattr(defaults, name)
        text = flag.help or first_sentence(docs.get(name, name.replace("_", " ")))
        option = flag.name or "--" + name.replace("_", "-")
        if kind is bool:
            # A switch turns the default off: --no-NAME for fields that default to True.
            if default:
                option = flag.name or "--no-" + name.replace("_", "-")
            action = "store_false" if default else "store_true"
            parser.add_argument(option, dest=name, action=action, default=default, help=text)
            continue
        parse = flag.type or (positive(flag.minimum) if kind is int else kind)
        extra: dict[str, Any] = {}
        if flag.choices is not None:
            extra["choices"] = flag.choices
        if flag.metavar is not None:
            extra["metavar"] = flag.metavar
        if flag.required:
            extra["required"] = True
        elif default is not None:
            text += " (default: %(default)s)"
        parser.add_argument(option, dest=name, type=parse, default=default, help=text, **extra)


def from_args(cls: type, args: argparse.Namespace, names: Sequence[str], **fixed: Any) -> Any:
    """An instance of ``cls`` from the parsed options of ``names`` and the ``fixed`` values."""
    return cls(**{name: getattr(args, name) for name in names}, **fixed)
