"""The type stubs match the built module (mypy's stubtest), and the package type-checks."""

import os
import subprocess
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))


CONFIG = os.path.join(HERE, "..", "pyproject.toml")


def _run(*args: str) -> subprocess.CompletedProcess:
    # from a folder without the source tree, so the installed package is the one checked
    return subprocess.run(
        [sys.executable, "-m", *args],
        capture_output=True,
        text=True,
        cwd=HERE,
        env={**os.environ, "PYTHONSAFEPATH": "1"},
    )


def test_stubs_match_the_native_module():
    pytest.importorskip("mypy")
    r = _run("mypy.stubtest", "auv", "--ignore-missing-stub", "--ignore-disjoint-bases", "--mypy-config-file", CONFIG)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_package_and_quickstart_type_check():
    pytest.importorskip("mypy")
    example = os.path.join(HERE, "..", "..", "examples", "python", "quickstart.py")
    r = _run("mypy", "--config-file", CONFIG, "--strict", "--no-incremental", "-p", "auv")
    assert r.returncode == 0, r.stdout + r.stderr
    r = _run("mypy", "--config-file", CONFIG, "--strict", "--no-incremental", example)
    assert r.returncode == 0, r.stdout + r.stderr
