"""The suite's engine check (tests/conftest.py): a test not marked `engine` that starts the engine fails, naming the
start, whether it starts it itself, through calib or from a child process; a marked test runs the engine as usual."""
import shutil
import subprocess
import sys
from pathlib import Path

INNER = '''
import os
import subprocess
import sys

import pytest

from calib.model import engine


def test_starts_liggghts_through_calib():
    subprocess.run([str(engine.liggghts_exe()), "-h"], capture_output=True)


def test_starts_calib_lmp_from_a_child_process():
    subprocess.run([sys.executable, "-c", "import subprocess; subprocess.run(['calib-lmp', '-in', 'cut.in'])"],
                   capture_output=True)


def test_starts_the_engine_by_its_absolute_path(tmp_path):
    exe = tmp_path / "calib-lmp-0123"
    exe.write_text("#!/bin/sh\\nexit 0\\n")
    exe.chmod(0o755)
    subprocess.run([str(exe)])


def test_starts_something_else():
    subprocess.run(["true"], check=True)


@pytest.mark.engine
def test_marked_sees_no_stand_in(tmp_path_factory):
    assert not os.environ.get("CALIB_ENGINE", "").startswith(str(tmp_path_factory.getbasetemp()))
'''


def test_an_unmarked_test_that_starts_the_engine_fails(tmp_path):
    shutil.copy(Path(__file__).with_name("conftest.py"), tmp_path / "conftest.py")
    (tmp_path / "test_inner.py").write_text(INNER)
    res = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rA", "-p", "no:cacheprovider", "-W", "ignore",
                          str(tmp_path / "test_inner.py")], capture_output=True, text=True, cwd=tmp_path)
    out = res.stdout
    assert res.returncode == 1, out
    assert "3 failed, 2 passed" in out, out
    for name in ("test_starts_liggghts_through_calib", "test_starts_calib_lmp_from_a_child_process",
                 "test_starts_the_engine_by_its_absolute_path"):
        assert f"FAILED test_inner.py::{name}" in out, out
        assert f"test_inner.py::{name} started the engine but is not marked engine" in out, out
    assert "PASSED test_inner.py::test_starts_something_else" in out, out
    assert "PASSED test_inner.py::test_marked_sees_no_stand_in" in out, out
