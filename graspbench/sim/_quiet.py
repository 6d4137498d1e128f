"""Silencing PyBullet's C-level banner lines, which would interleave with CLI output."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys

_LIBC = ctypes.CDLL(None)


@contextlib.contextmanager
def c_output_silenced():
    """Send file descriptors 1 and 2 to /dev/null for the duration.

    PyBullet's C code writes its build banner (stderr, on import) and an "argv[0]=" line
    (stdout, on connect) past ``sys.stdout``; Python exceptions raised inside still
    propagate and are printed after the descriptors are restored.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:  # no usable standard streams: nothing to protect
        yield
        return
    try:
        with open(os.devnull, "wb") as devnull:
            os.dup2(devnull.fileno(), 1)
            os.dup2(devnull.fileno(), 2)
            yield
    finally:
        # C stdio buffers its output when stdout is a pipe; flush it while it still goes
        # to /dev/null.
        _LIBC.fflush(None)
        for fd, copy in zip((1, 2), saved, strict=True):
            os.dup2(copy, fd)
            os.close(copy)
