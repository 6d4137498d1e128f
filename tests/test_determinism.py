"""CPU-dispatch pinning and the platform fingerprint (graspbench/determinism.py)."""

import csv
import json
import os
import sys

import pytest
from conftest import run_process

from graspbench import determinism
from graspbench.protocols.compare import compare_runs

# Settings that make glibc, OpenBLAS and numpy pick other code paths on an x86-64 machine
# with AVX2 and FMA: the stand-in for a second machine. Each changes the `ci` table when
# graspbench does not pin the dispatch (seen on a 2-core AMD EPYC).
OTHER_DISPATCH = {
    "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA",
    "OPENBLAS_CORETYPE": "Prescott",
    "NPY_DISABLE_CPU_FEATURES": "X86_V3",
    "ONEDNN_MAX_CPU_ISA": "SSE41",
}
PROTOCOL = "ci"
"""18 isolated household trials: a few seconds, and enough physics to show a divergence."""


def _run(out, extra_env):
    env = {k: v for k, v in os.environ.items() if k not in OTHER_DISPATCH}
    env.pop(determinism.NATIVE_ENV, None)
    env.update(extra_env)
    result = run_process(
        "run", "--planner", "random", "--protocol", PROTOCOL, "--out", out, env=env
    )
    assert result.returncode == 0, result.stderr
    with open(out / "trials.csv", newline="") as handle:
        rows = [{k: v for k, v in r.items() if k != "plan_ms"} for r in csv.DictReader(handle)]
    return rows, json.loads((out / "config.json").read_text())["platform"]


def _has_avx2_fma():
    try:
        flags = open("/proc/cpuinfo").read()
    except OSError:
        return False
    return " avx2" in flags and " fma" in flags


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's dispatch")
def test_pinned_tables_are_identical_under_another_cpu_dispatch(tmp_path):
    default, platform_a = _run(tmp_path / "default", {})
    other, platform_b = _run(tmp_path / "other", OTHER_DISPATCH)
    assert default == other and len(default) == 18
    assert platform_a == platform_b  # the pins override what the environment asked for
    assert platform_a["dispatch"]["libm"] == determinism.LIBM_HWCAPS
    assert platform_a["dispatch"]["OPENBLAS_CORETYPE"] == "Prescott"


@pytest.mark.slow
@pytest.mark.skipif(not _has_avx2_fma(), reason="the other dispatch only differs with AVX2 and FMA")
def test_native_dispatch_is_what_the_pins_remove(tmp_path):
    native = {determinism.NATIVE_ENV: "1"}
    default, platform_a = _run(tmp_path / "default", native)
    other, platform_b = _run(tmp_path / "other", {**native, **OTHER_DISPATCH})
    assert platform_a["dispatch"]["libm"] == "native"
    assert default != other


def test_libm_pin_replaces_only_the_hwcaps_tunable():
    pinned = determinism._tunables_with_libm_pin("glibc.malloc.check=3:glibc.cpu.hwcaps=-AVX2")
    assert pinned == f"glibc.malloc.check=3:glibc.cpu.hwcaps={determinism.LIBM_HWCAPS}"
    assert determinism.libm_pinned({"GLIBC_TUNABLES": pinned})
    assert not determinism.libm_pinned({"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2"})
    assert not determinism.libm_pinned({})


def test_load_time_pins_leave_loaded_libraries_alone(monkeypatch):
    for variable in determinism.LOAD_TIME_PINS:
        monkeypatch.delenv(variable, raising=False)
    monkeypatch.delenv(determinism.NATIVE_ENV, raising=False)
    monkeypatch.setitem(sys.modules, "torch", sys.modules.get("torch", object()))
    monkeypatch.delitem(sys.modules, "numpy")  # as if numpy had not been imported yet
    determinism.pin_load_time_dispatch()
    assert os.environ["OPENBLAS_CORETYPE"] == "Prescott"
    assert "ONEDNN_MAX_CPU_ISA" not in os.environ  # torch counts as loaded here
    state = determinism.dispatch_state()
    assert state["OPENBLAS_CORETYPE"] == "Prescott" and state["ONEDNN_MAX_CPU_ISA"] == "native"
    assert determinism.pinned_environment()["OPENBLAS_CORETYPE"] == "Prescott"
    monkeypatch.setenv(determinism.NATIVE_ENV, "1")
    assert determinism.pinned_environment() == {determinism.NATIVE_ENV: "1"}


def test_fingerprint_key_and_difference():
    a = determinism.platform_fingerprint()
    assert a["key"] == determinism.fingerprint_key(a) and len(a["key"]) == 12
    b = {**a, "cpu": "Another CPU", "libc": "glibc-2.99"}
    b["key"] = determinism.fingerprint_key(b)
    assert b["key"] != a["key"]
    assert determinism.describe_difference(a, b) == (
        f"cpu {a['cpu']} vs Another CPU, libc {a['libc']} vs glibc-2.99"
    )
    assert determinism.describe_difference(a, a) == "none"


def _copy_run(source, target, platform=None, change_line=None):
    target.mkdir()
    config = json.loads((source / "config.json").read_text())
    if platform is not None:
        config["platform"] = platform
    (target / "config.json").write_text(json.dumps(config))
    lines = (source / "trials.csv").read_text().splitlines(keepends=True)
    if change_line is not None:
        cells = lines[change_line].split(",")
        cells[22] = "9999"  # the steps column
        lines[change_line] = ",".join(cells)
    (target / "trials.csv").write_text("".join(lines))


def test_exact_compare_fails_on_one_platform_and_reports_across_platforms(tmp_path):
    from graspbench.protocols.runner import run_protocol
    from graspbench.protocols.spec import load_protocol

    protocol = load_protocol("ci").with_overrides(objects="primitives")
    run_protocol(protocol, "random", tmp_path / "base", progress=False)
    platform = json.loads((tmp_path / "base" / "config.json").read_text())["platform"]
    _copy_run(tmp_path / "base", tmp_path / "same", change_line=2)
    regressed, lines = compare_runs(tmp_path / "base", tmp_path / "same", exact=True)
    assert regressed and "DIFFERS" in lines[-1] and "same platform" in lines[-1]
    elsewhere = {**platform, "cpu": "Another CPU"}
    _copy_run(tmp_path / "base", tmp_path / "other", platform=elsewhere, change_line=2)
    regressed, lines = compare_runs(tmp_path / "base", tmp_path / "other", exact=True)
    assert not regressed and "platforms differ: cpu" in lines[-1]
    assert "Another CPU" in lines[-1]
    _copy_run(tmp_path / "base", tmp_path / "again", platform=elsewhere)
    regressed, lines = compare_runs(tmp_path / "base", tmp_path / "again", exact=True)
    assert not regressed and lines[-1].startswith("trials.csv: identical")


def test_aten_is_pinned_only_on_a_cpu_that_has_avx2(monkeypatch):
    monkeypatch.delenv(determinism.NATIVE_ENV, raising=False)
    monkeypatch.delenv("ATEN_CPU_CAPABILITY", raising=False)
    monkeypatch.delitem(sys.modules, "torch", raising=False)
    monkeypatch.setattr(determinism, "_cpu_flags", lambda: ["sse4_2", "avx"])
    determinism.pin_load_time_dispatch()
    assert "ATEN_CPU_CAPABILITY" not in os.environ
    assert os.environ["ONEDNN_MAX_CPU_ISA"] == "AVX2"  # a cap: safe on any CPU
    monkeypatch.setattr(determinism, "_cpu_flags", lambda: ["avx", "avx2", "fma"])
    determinism.pin_load_time_dispatch()
    assert os.environ["ATEN_CPU_CAPABILITY"] == "avx2"


def test_a_run_of_another_platform_is_not_resumed(tmp_path):
    from graspbench.protocols.runner import RunError, run_protocol
    from graspbench.protocols.spec import load_protocol

    protocol = load_protocol("ci").with_overrides(objects="primitives")
    out = tmp_path / "run"
    run_protocol(protocol, "random", out, progress=False)
    config = json.loads((out / "config.json").read_text())
    config["platform"] = {**config["platform"], "cpu": "Another CPU", "key": "0" * 12}
    (out / "config.json").write_text(json.dumps(config))
    with pytest.raises(RunError, match="another platform .*cpu Another CPU vs"):
        run_protocol(protocol, "random", out, resume=True, progress=False)
    run_protocol(protocol, "random", out, overwrite=True, progress=False)
