"""Protocol definitions: TOML files under ``protocols/``, resolved by name or path."""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from graspbench.errors import GraspbenchError
from graspbench.resources import data_root
from graspbench.sim.scenes import MAX_SCENE_OBJECTS, SCENE_KINDS
from graspbench.sim.world import SOLVER_RESIDUAL_M_S

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

KINDS = ("isolated", "clutter")
NOT_FOR_KIND = {
    "isolated": frozenset({"rounds", "num_objects"}),
    "clutter": frozenset({"trials_per_object"}),
}
"""Protocol fields that a protocol of each kind does not use, so cannot override."""
OVERRIDE_NAMES = {
    "trials_per_object": "--trials",
    "rounds": "--rounds",
    "solver_residual": "--solver-residual",
}
"""How the command line spells the overridable fields."""


class ProtocolError(GraspbenchError, ValueError):
    """An unknown protocol or a malformed protocol file; the message names it."""


@dataclass(frozen=True)
class Protocol:
    """A benchmark protocol.

    Attributes:
        name: Protocol name (written into every result row).
        kind: ``isolated`` (one attempt per trial, each object equally often) or
            ``clutter`` (rounds of repeated grasps until the table is empty or the
            consecutive-failure limit is reached).
        scene: Scene builder: ``isolated``, ``pile`` or ``packed``.
        objects: Object set name or folder.
        num_objects: Objects per clutter scene.
        trials_per_object: Isolated trials per object.
        rounds: Clutter rounds.
        max_consecutive_failures: A round ends after this many failures in a row.
        image_size: Camera image side (px).
        noise: Depth noise on.
        seed: Base seed; every trial or round is built from (seed, index) alone.
        scale_min: Each scene object is scaled by a factor uniform in
            [scale_min, scale_max], relative to its set's manifest scale (VGN's per-object
            scaling); 1 and 1 scale nothing.
        scale_max: See ``scale_min``.
        solver_residual: The physics solver's early-stopping threshold (m/s, velocity
            error per constraint; PyBullet's default 1e-7). A larger one makes steps
            cheaper and changes individual outcomes (docs/performance.md).
    """

    name: str
    kind: str
    scene: str
    objects: str = "household"
    num_objects: int = 1
    trials_per_object: int = 1
    rounds: int = 1
    max_consecutive_failures: int = 1
    image_size: int = 128
    noise: bool = True
    seed: int = 0
    scale_min: float = 1.0
    scale_max: float = 1.0
    solver_residual: float = SOLVER_RESIDUAL_M_S

    def as_dict(self) -> dict:
        """Plain form, e.g. for ``config.json``.

        Fields left at a default that predates them (the scale range 1-1, PyBullet's solver
        residual) are left out, so configs written before those fields existed still match.
        """
        fields_ = asdict(self)
        if self.object_scale() is None:
            del fields_["scale_min"], fields_["scale_max"]
        if self.solver_residual == SOLVER_RESIDUAL_M_S:
            del fields_["solver_residual"]
        return fields_

    def object_scale(self) -> tuple[float, float] | None:
        """The per-object scale range (low, high), or None when it scales nothing."""
        if self.scale_min == 1.0 and self.scale_max == 1.0:
            return None
        return self.scale_min, self.scale_max

    def with_overrides(self, **overrides) -> Protocol:
        """A copy with the non-None overrides applied and validated.

        Raises:
            ProtocolError: If an override does not apply to the protocol's kind
                (``trials_per_object`` on a clutter-type protocol, ``rounds`` or
                ``num_objects`` on an isolated one), or the result is invalid.
        """
        given = {k for k, v in overrides.items() if v is not None}
        foreign = sorted(given & NOT_FOR_KIND[self.kind])
        if foreign:
            raise ProtocolError(
                f"protocol '{self.name}' is of kind {self.kind}: "
                f"{', '.join(OVERRIDE_NAMES.get(k, k) for k in foreign)} does not apply to it"
            )
        changed = replace(self, **{k: v for k, v in overrides.items() if v is not None})
        return _validated(changed, "command-line override")


def protocols_root() -> Path:
    """The repository's ``protocols/`` folder."""
    return data_root() / "protocols"


def protocol_names() -> list[str]:
    """Names of the protocol files shipped in ``protocols/``."""
    return sorted(p.stem for p in protocols_root().glob("*.toml"))


def load_protocol(name_or_path: str) -> Protocol:
    """Read a protocol by shipped name or from a TOML file.

    Raises:
        ProtocolError: If it is unknown or malformed; the message names the file.
    """
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = protocols_root() / f"{name_or_path}.toml"
        if not protocols_root().is_dir():
            raise ProtocolError(
                f"no protocols folder at {protocols_root()} (set GRASPBENCH_DATA to a folder "
                "holding protocols/, objects/ and models/, or unset it)"
            )
        if not path.is_file():
            raise ProtocolError(
                f"unknown protocol '{name_or_path}': valid protocols are "
                f"{', '.join(protocol_names())}, or a path to a .toml file"
            )
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ProtocolError(f"{path}: cannot read the protocol file ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ProtocolError(f"{path}: malformed protocol file ({exc})") from None
    known = {f.name: f for f in fields(Protocol)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ProtocolError(f"{path}: unknown keys {', '.join(unknown)}")
    missing = [k for k in ("name", "kind", "scene") if k not in data]
    if missing:
        raise ProtocolError(f"{path}: missing keys {', '.join(missing)}")
    for key, value in data.items():
        expected = {"str": str, "int": int, "bool": bool, "float": float}[str(known[key].type)]
        if expected is float and type(value) is int:
            value = data[key] = float(value)
        if type(value) is not expected:
            raise ProtocolError(
                f"{path}: '{key}' must be {known[key].type}, got {type(value).__name__}"
            )
    return _validated(Protocol(**data), str(path))


def _validated(protocol: Protocol, where: str) -> Protocol:
    problems = []
    if protocol.kind not in KINDS:
        problems.append(f"kind must be one of {', '.join(KINDS)}")
    if protocol.scene not in SCENE_KINDS:
        problems.append(f"scene must be one of {', '.join(SCENE_KINDS)}")
    if (protocol.kind == "isolated") != (protocol.scene == "isolated"):
        problems.append("kind 'isolated' goes with scene 'isolated', and only with it")
    if protocol.num_objects > MAX_SCENE_OBJECTS:
        problems.append(f"num_objects must be at most {MAX_SCENE_OBJECTS}")
    for key in ("num_objects", "trials_per_object", "rounds", "max_consecutive_failures"):
        if getattr(protocol, key) < 1:
            problems.append(f"{key} must be at least 1")
    if protocol.image_size < 2:
        problems.append("image_size must be at least 2")
    if protocol.seed < 0:
        problems.append("seed must not be negative")
    if not 0 < protocol.solver_residual < 1:
        problems.append("solver_residual must be in (0, 1) m/s")
    if not 0 < protocol.scale_min <= protocol.scale_max:
        problems.append("scale_min and scale_max must satisfy 0 < scale_min <= scale_max")
    if problems:
        raise ProtocolError(f"{where}: {'; '.join(problems)}")
    return protocol
