"""CPU-independent numerics: pinning the libraries' CPU dispatch, and the platform fingerprint.

Several libraries under graspbench choose their machine code by the CPU they find, and the
variants round differently in the last bit, which a grasp's physics can amplify into another
outcome. graspbench pins each such choice to a variant every x86-64 machine runs:

- glibc's libm (``sin``, ``cos``, ``exp``, ``atan2``, ``pow`` ... in Bullet, in
  ``math`` and in numpy's random generators) has SSE2, AVX and FMA builds, picked when the
  process starts. Only ``GLIBC_TUNABLES`` set before the process exists can pin it, so the
  command line re-executes itself once with it (:func:`reexec_pinned`).
- OpenBLAS (numpy's ``dot``, ``norm``, ``@``) has a kernel set per CPU generation;
  ``OPENBLAS_CORETYPE`` pins it when numpy loads.
- numpy's own SIMD loops (AVX2 and AVX-512 builds); ``NPY_DISABLE_CPU_FEATURES`` keeps them
  at numpy's baseline when numpy loads.
- PyTorch: oneDNN's convolutions and ATen's vector kernels (the learned planners). These are
  pinned at AVX2 rather than at the baseline, which doubles a learned planner's planning
  time; a machine without AVX2 (or one whose oneDNN blocks differently) may therefore still
  differ there, and the fingerprint says which machine a table came from.

The pins are applied by ``import graspbench`` for the variables read when a library loads
(if that library is not loaded yet) and by the console script for ``GLIBC_TUNABLES``.
Setting ``GRASPBENCH_NATIVE_DISPATCH=1`` turns all of them off (each library picks for its
CPU again); the fingerprint then says so.
"""

from __future__ import annotations

import hashlib
import os
import platform
import sys
from collections.abc import Mapping, Sequence
from importlib.metadata import PackageNotFoundError, version

NATIVE_ENV = "GRASPBENCH_NATIVE_DISPATCH"
"""Set to 1 to leave every library's CPU dispatch alone (faster on some machines, tables may
then depend on the CPU)."""
TUNABLES_ENV = "GLIBC_TUNABLES"
HWCAPS_TUNABLE = "glibc.cpu.hwcaps"
LIBM_HWCAPS = "-AVX,-AVX2,-FMA,-FMA4"
"""glibc >= 2.26 names; with these masked every libm ifunc resolves to its SSE2 build."""

LOAD_TIME_PINS: dict[str, tuple[str, str]] = {
    # variable: (value, the module whose loading reads it)
    "OPENBLAS_CORETYPE": ("Prescott", "numpy"),
    "NPY_DISABLE_CPU_FEATURES": ("X86_V3 X86_V4 AVX512_ICL AVX512_SPR", "numpy"),
    "ONEDNN_MAX_CPU_ISA": ("AVX2", "torch"),
    "ATEN_CPU_CAPABILITY": ("avx2", "torch"),
}
"""Dispatch settings read from the environment when their library loads."""
REQUIRED_FLAGS = {"ATEN_CPU_CAPABILITY": ("avx2", "fma")}
"""Pins set only on CPUs with these features: ATen takes its variable as an order, and would
run AVX2 code on a CPU without it (the others are caps or baselines, safe anywhere)."""

CPU_FLAGS = ("sse4_2", "avx", "avx2", "fma", "fma4", "avx512f", "avx512bw", "avx512vl", "amx_tile")
"""The CPU features that decide which variant a library picks; recorded in the fingerprint."""
FINGERPRINT_PACKAGES = ("pybullet", "numpy", "torch", "opencv-python-headless")
"""Packages whose builds carry the numerics of a trial (numpy's version names its OpenBLAS)."""


def native_dispatch() -> bool:
    """True if the user asked graspbench to leave the CPU dispatch alone."""
    return os.environ.get(NATIVE_ENV, "") not in ("", "0")


def _tunables_with_libm_pin(current: str) -> str:
    """``current`` GLIBC_TUNABLES with the hwcaps entry replaced by graspbench's."""
    kept = [t for t in current.split(":") if t and not t.startswith(HWCAPS_TUNABLE + "=")]
    return ":".join([*kept, f"{HWCAPS_TUNABLE}={LIBM_HWCAPS}"])


def libm_pinned(environ: Mapping[str, str] | None = None) -> bool:
    """True if this process started with graspbench's libm pin in ``GLIBC_TUNABLES``."""
    environ = os.environ if environ is None else environ
    entries = environ.get(TUNABLES_ENV, "").split(":")
    return f"{HWCAPS_TUNABLE}={LIBM_HWCAPS}" in entries


def _is_glibc_linux() -> bool:
    return sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"


def reexec_pinned(argv: Sequence[str] | None = None) -> None:
    """Re-execute this process with libm pinned, unless it is already (or may not be).

    Called by the console script before it does anything: glibc reads ``GLIBC_TUNABLES``
    only when a process starts. Worker processes inherit the pinned environment. Returns
    only if no re-execution is needed or possible (not glibc, native dispatch asked for,
    or ``exec`` failed, in which case the run goes on unpinned and its fingerprint says so).

    Args:
        argv: The full command line to re-run (default: ``sys.orig_argv``).
    """
    if native_dispatch() or not _is_glibc_linux() or libm_pinned():
        return
    environ = dict(os.environ)
    environ[TUNABLES_ENV] = _tunables_with_libm_pin(environ.get(TUNABLES_ENV, ""))
    command = list(sys.orig_argv if argv is None else argv)
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        os.execve(sys.executable, command, environ)
    except OSError:
        return


def pin_load_time_dispatch() -> None:
    """Set the load-time dispatch variables for every library not loaded yet.

    A library already loaded keeps its choice; its variable is then left alone too, so that
    worker processes spawned from here choose as this process did.
    """
    if native_dispatch():
        return
    flags = set(_cpu_flags())
    for variable, (value, module) in LOAD_TIME_PINS.items():
        if module not in sys.modules and flags.issuperset(REQUIRED_FLAGS.get(variable, ())):
            os.environ[variable] = value


def pinned_environment() -> dict[str, str]:
    """The pinned variables as this process has them, for workers started elsewhere (Ray)."""
    if native_dispatch():
        return {NATIVE_ENV: os.environ[NATIVE_ENV]}
    environ = {
        variable: value
        for variable, (value, _) in LOAD_TIME_PINS.items()
        if os.environ.get(variable) == value
    }
    if libm_pinned():
        environ[TUNABLES_ENV] = os.environ[TUNABLES_ENV]
    return environ


def dispatch_state() -> dict[str, str]:
    """Each dispatch layer and how it is set in this process: its pinned value or 'native'."""
    state = {"libm": LIBM_HWCAPS if libm_pinned() else "native"}
    for variable, (value, _) in LOAD_TIME_PINS.items():
        state[variable] = value if os.environ.get(variable) == value else "native"
    return state


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cpu_flags() -> list[str]:
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("flags"):
                    present = set(line.split(":", 1)[1].split())
                    return [flag for flag in CPU_FLAGS if flag in present]
    except OSError:
        pass
    return []


def _package_build(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "-"


def platform_fingerprint() -> dict:
    """What a table's numerics depend on besides graspbench: CPU, libc, builds, dispatch.

    Returns:
        ``machine``, ``cpu`` (model name), ``cpu_flags`` (those of CPU_FLAGS present),
        ``libc``, ``packages`` (name -> version), ``dispatch`` (see :func:`dispatch_state`)
        and ``key``, a short hash of all of them: two runs with one key come from the same
        platform, so their same-seed tables must be identical.
    """
    fingerprint = {
        "machine": platform.machine(),
        "cpu": _cpu_model(),
        "cpu_flags": _cpu_flags(),
        "libc": "-".join(platform.libc_ver()) or "-",
        "packages": {name: _package_build(name) for name in FINGERPRINT_PACKAGES},
        "dispatch": dispatch_state(),
    }
    fingerprint["key"] = fingerprint_key(fingerprint)
    return fingerprint


def fingerprint_key(fingerprint: Mapping) -> str:
    """A 12-hex-digit hash of a fingerprint's fields (its own ``key`` aside)."""
    text = repr(sorted((k, repr(v)) for k, v in fingerprint.items() if k != "key"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def describe_difference(a: Mapping, b: Mapping) -> str:
    """The fields in which two fingerprints differ, for a one-line message."""
    fields = [k for k in sorted(set(a) | set(b)) if k != "key" and a.get(k) != b.get(k)]
    return ", ".join(f"{k} {a.get(k, '-')!s} vs {b.get(k, '-')!s}" for k in fields) or "none"
