"""What produced a table, dataset or checkpoint: the versions recorded beside it."""

from __future__ import annotations

import platform
from importlib.metadata import version

RECORDED_PACKAGES = ("graspbench", "pybullet", "numpy", "gymnasium")


def package_versions() -> dict[str, str]:
    """Installed versions of the packages that determine simulated results, and Python's."""
    versions = {name: version(name) for name in RECORDED_PACKAGES}
    versions["python"] = platform.python_version()
    return versions
