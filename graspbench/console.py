"""The ``graspbench`` console script: pin libm's CPU dispatch first, then run the command.

Kept apart from :mod:`graspbench.cli` so that the re-execution that pins libm (see
:mod:`graspbench.determinism`) happens before the command line's imports, not after them.
"""

from __future__ import annotations

from graspbench.determinism import reexec_pinned


def main() -> int:
    """Entry point of the ``graspbench`` console script; returns the exit status."""
    reexec_pinned()
    from graspbench.cli import main as run_command_line

    return run_command_line()
