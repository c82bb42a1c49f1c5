"""The fast set stays fast: a test that starts a process without an ``integration`` (or
``browser``) mark fails, saying so (the rule of ``tests/conftest.py``)."""

from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

INNER = '''
import subprocess
import sys

import pytest


def test_unmarked():
    subprocess.run([sys.executable, "-c", "pass"], check=True)


@pytest.mark.integration
def test_marked():
    subprocess.run([sys.executable, "-c", "pass"], check=True)


def test_in_process():
    assert sum([1, 2]) == 3
'''


@pytest.mark.integration
def test_a_test_that_starts_a_process_without_a_mark_fails_saying_so(pytester):
    pytester.makeconftest((Path(__file__).parent / "conftest.py").read_text())
    pytester.makeini("[pytest]\nmarkers =\n    integration: x\n    browser: x\n")
    pytester.makepyfile(test_inner=INNER)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-p", "no:randomly")
    result.assert_outcomes(passed=2, failed=1)
    result.stdout.fnmatch_lines(["*test_inner.py::test_unmarked starts a process*mark it "
                                 "integration*"])
