"""Where the shipped data lives: object sets, protocols and model checkpoints.

In a source checkout (an editable install) they are the repository's ``objects/``,
``protocols/`` and ``models/``; a wheel installs the same folders under the environment's
``share/graspbench/``. ``GRASPBENCH_DATA`` names another folder holding all three.
"""

from __future__ import annotations

import os
import sysconfig
from pathlib import Path

DATA_ENV = "GRASPBENCH_DATA"
"""Environment variable naming a folder with ``objects/``, ``protocols/`` and ``models/``."""
SOURCE_ROOT = Path(__file__).resolve().parents[1]
"""The repository root, when graspbench runs from its source tree."""
INSTALLED_ROOT = Path(sysconfig.get_path("data")) / "share" / "graspbench"
"""Where a wheel installs the data (``[tool.setuptools.data-files]`` in pyproject.toml)."""


def data_root() -> Path:
    """The folder holding ``objects/``, ``protocols/`` and ``models/``.

    ``$GRASPBENCH_DATA`` if set; else the source tree's, if graspbench runs from one; else
    the installed copy.
    """
    if os.environ.get(DATA_ENV):
        return Path(os.environ[DATA_ENV])
    if (SOURCE_ROOT / "protocols").is_dir():
        return SOURCE_ROOT
    return INSTALLED_ROOT
