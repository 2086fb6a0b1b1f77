"""pytest configuration for the reference tests (run from the repo root:
build/venv/bin/python -m pytest tests/ref)."""

import itertools
import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import fkfref  # noqa: E402


@pytest.fixture
def fkf_run(tmp_path):
    """fkf_run(runs) -> parsed driver output; problem files are kept in the
    test's tmp_path (named in failure messages) for reproduction.  A missing
    driver fails the test, it never skips it."""
    counter = itertools.count()

    def go(runs, name="problem"):
        path = tmp_path / ("%s_%d.txt" % (name, next(counter)))
        return fkfref.run(runs, path)
    return go


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_makereport(item, call):
    # name the problem files of a failing test so it can be reproduced
    if call.excinfo is not None and "tmp_path" in getattr(item, "funcargs", {}):
        files = sorted(str(p) for p in item.funcargs["tmp_path"].glob("*.txt"))
        if files:
            item.add_report_section("call", "problem files",
                                    "\n".join(files) + "\nreproduce: %s FILE" % fkfref.DRIVER)
