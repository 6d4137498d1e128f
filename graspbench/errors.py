"""The base of every error graspbench raises for bad input or an impossible request."""

from __future__ import annotations


class GraspbenchError(Exception):
    """An error whose message alone tells the user what went wrong (no traceback needed).

    Every graspbench error class derives from it (and from the built-in class it used to
    be, ``ValueError`` or ``RuntimeError``, so existing ``except`` clauses keep working);
    the command line catches it once and prints its message in one line, exit status 2.
    """
