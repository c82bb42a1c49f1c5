"""Shared fixtures of the model tests (the default parameter set and the two variants),
and the rule that keeps the fast set fast: a test that starts a process is marked
``integration`` (or ``browser``), or it fails saying so.

The fast set is ``pytest -m "not integration and not browser and not slow"``.
"""

import contextlib
import subprocess

import pytest

from twin.blas import limit_blas_threads

# libraries that start a process when first imported, which is their doing, not a
# test's: glfw (through mujoco) asks a Python process for its library's version, and
# matplotlib's font manager runs fc-list to build its cache on a fresh machine
with contextlib.suppress(ImportError):
    import mujoco  # noqa: F401
with contextlib.suppress(ImportError):
    import matplotlib.font_manager  # noqa: F401

# the tests run the core in-process with BLAS as the command line runs it (twin/blas.py)
limit_blas_threads()

_ORIGINAL_POPEN_INIT = subprocess.Popen.__init__
_unmarked: list[str] = []  # the node id of the test being set up or run without a mark


def _guarded_popen_init(self, *args, **kwargs):
    if _unmarked:
        self._child_created = False  # for Popen.__del__ of this half-made object
        command = args[0] if args else kwargs.get("args")
        raise RuntimeError(f"{_unmarked[0]} starts a process ({str(command)[:120]}): mark "
                           f"it integration (or browser), so the fast set stays fast")
    _ORIGINAL_POPEN_INIT(self, *args, **kwargs)


subprocess.Popen.__init__ = _guarded_popen_init


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """Before any fixture of ``item`` is set up (module-scoped servers included)."""
    _unmarked.clear()
    if not any(item.get_closest_marker(m) for m in ("integration", "browser")):
        _unmarked.append(item.nodeid)


@pytest.hookimpl(trylast=True)
def pytest_runtest_teardown(item, nextitem):
    _unmarked.clear()


@pytest.fixture(scope="session")
def params():
    from twin import params as params_mod

    return params_mod.load()


@pytest.fixture(scope="session")
def twin_model(params):
    from twin.model.car import CarModel

    return CarModel(params, variant="twin")


@pytest.fixture(scope="session")
def free_model(params):
    from twin.model.car import CarModel

    return CarModel(params, variant="free")


@pytest.fixture(scope="session")
def twin_linear(twin_model):
    from twin.model.linear import linearize

    return linearize(twin_model)
