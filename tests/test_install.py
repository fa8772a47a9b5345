"""The bundled two-link URDFs are found from a checkout and from a non-editable install."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import dobc
from dobc import two_link as tl

#: The project root: tests/ is one level below it.
ROOT = Path(__file__).resolve().parents[1]
KINDS = ["nominal", "true"]


def test_checkout_has_the_urdfs():
    assert (ROOT / "pyproject.toml").is_file()
    assert (ROOT / "urdf").is_dir()
    for kind in KINDS:
        assert (ROOT / "urdf" / f"two_link_{kind}.urdf").is_file()


@pytest.mark.parametrize("kind", KINDS)
def test_urdf_path_is_the_checkouts_file(kind):
    found = tl.urdf_path(kind)
    assert found.is_file()
    assert found.name == f"two_link_{kind}.urdf"
    assert found.read_bytes() == (ROOT / "urdf" / found.name).read_bytes()


def test_fallback_to_checkout_without_data_package(monkeypatch):
    """Without an importable ``dobc.urdf`` (a bare checkout on sys.path), urdf/ beside src/."""
    if Path(dobc.__file__).resolve().parent != ROOT / "src" / "dobc":
        pytest.skip("dobc is not imported from this checkout's src/ (non-editable install)")

    def no_package(name):
        raise ModuleNotFoundError(f"No module named {name!r}")

    monkeypatch.setattr(tl.resources, "files", no_package)
    assert tl.urdf_path("true") == ROOT / "urdf" / "two_link_true.urdf"


_CHECK_INSTALLED = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    import dobc
    target = Path(sys.argv[1]).resolve()
    path = dobc.two_link.urdf_path("true")
    assert Path(dobc.__file__).resolve().is_relative_to(target), dobc.__file__
    assert path.resolve().is_relative_to(target), path
    robot = dobc.RobotModel.from_urdf(path)
    assert (robot.nq, robot.nv) == (2, 2), robot
    assert abs(robot.total_mass() - 1.4) < 1e-12, robot.total_mass()
    print("OK", path)
    """
)


def _pip_install(src: Path, target: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "pip", "install", "--no-deps", "--target", str(target)]
    env = {**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1", "PIP_NO_INPUT": "1"}
    return subprocess.run(
        [*cmd, *extra, str(src)], capture_output=True, text=True, env=env, timeout=300
    )


@pytest.mark.slow
def test_non_editable_install_finds_the_urdfs(tmp_path):
    # Build from a copy: an in-tree build would write build/ into the checkout.
    src = tmp_path / "project"
    shutil.copytree(
        ROOT,
        src,
        ignore=shutil.ignore_patterns(
            ".git", "build", "dist", ".venv*", "__pycache__", "*.egg-info", ".*_cache", "out"
        ),
    )
    target = tmp_path / "site"
    # No isolation needs setuptools>=77 in this environment; otherwise let pip fetch it.
    result = _pip_install(src, target, "--no-build-isolation")
    if result.returncode != 0:
        shutil.rmtree(target, ignore_errors=True)
        result = _pip_install(src, target)
    assert result.returncode == 0, result.stdout + result.stderr
    for kind in KINDS:
        installed = target / "dobc" / "urdf" / f"two_link_{kind}.urdf"
        assert installed.read_bytes() == (ROOT / "urdf" / installed.name).read_bytes()

    env = {**os.environ, "PYTHONPATH": str(target)}
    run = subprocess.run(
        [sys.executable, "-c", _CHECK_INSTALLED, str(target)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=120,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.startswith("OK")


def test_every_subpackage_is_installed():
    """pyproject lists the packages a non-editable install copies: each folder of
    src/dobc with an __init__.py must be among them (a missing one imports from a
    checkout and fails from a wheel)."""
    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "packages"
    ])  # fmt: skip
    found = {
        ".".join(p.parent.relative_to(ROOT / "src").parts)
        for p in (ROOT / "src" / "dobc").rglob("__init__.py")
    }
    assert found <= listed, sorted(found - listed)
