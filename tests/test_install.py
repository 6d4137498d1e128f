"""A non-editable install (a wheel) finds its protocols, objects and models."""

import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_install_runs_the_ci_protocol(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q", "-w", str(wheels)],
        check=True,
        capture_output=True,
        timeout=600,
    )
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    # The dependencies come from this environment (a path entry: its .pth files, the
    # editable install of the source tree among them, are not read).
    Path(site, "dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")
    (wheel,) = wheels.glob("graspbench-*.whl")
    subprocess.run(
        [str(python), "-m", "pip", "install", "--no-deps", "-q", str(wheel)],
        check=True,
        capture_output=True,
        timeout=600,
    )
    workdir = tmp_path / "elsewhere"
    workdir.mkdir()
    where = subprocess.run(
        [str(python), "-c", "import graspbench.resources as r; print(r.data_root())"],
        check=True,
        capture_output=True,
        text=True,
        cwd=workdir,
    ).stdout.strip()
    assert Path(where) == env_dir / "share" / "graspbench"
    for planner in ("random", "mlgsl"):
        result = subprocess.run(
            [
                str(env_dir / "bin" / "graspbench"),
                "run",
                "--planner",
                planner,
                "--protocol",
                "ci",
                "--out",
                str(workdir / planner),
            ],
            capture_output=True,
            text=True,
            timeout=600,
            cwd=workdir,
        )
        assert result.returncode == 0, result.stderr
        expected = ROOT / "results" / ("ci" if planner == "random" else "ci-mlgsl") / "summary.csv"
        got = (workdir / planner / "summary.csv").read_text().splitlines()[1].split(",")[:8]
        assert got == expected.read_text().splitlines()[1].split(",")[:8]


def test_every_shipped_set_is_packaged_as_data():
    import tomllib

    from graspbench.sim.objectsets import SHIPPED_SETS

    data_files = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "data-files"
    ]
    for name in SHIPPED_SETS:
        assert data_files.get(f"share/graspbench/objects/{name}") == [f"objects/{name}/*"], name
