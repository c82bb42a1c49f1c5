"""Build step of the wheel: a copy of ``config/`` and ``web/`` inside the package.

The repository keeps both at its top level (the tests and the documentation read them
there); an installed twin finds them as ``twin/_resources/config`` and
``twin/_resources/web`` (``twin/resources.py``). The copy happens in the build folder
only, so the source tree never holds a second copy; an editable install reads the
checkout's folders and copies nothing. Everything else is in ``pyproject.toml``.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
# top-level folders shipped inside the package, and where (twin/resources.py: PACKAGED)
SHIPPED = ("config", "web")
PACKAGED = Path("twin", "_resources")


class BuildPyWithResources(build_py):
    """``build_py`` plus the copies of :data:`SHIPPED` under :data:`PACKAGED`."""

    def run(self):
        super().run()
        if self.editable_mode:
            return
        for name in SHIPPED:
            source = HERE / name
            if not source.is_dir():  # an sdist without them (MANIFEST.in) would ship none
                raise FileNotFoundError(f"{source}: missing; the wheel needs a copy of it")
            target = Path(self.build_lib, PACKAGED, name)
            shutil.rmtree(target, ignore_errors=True)  # nothing left from an older build
            shutil.copytree(source, target,
                            ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))

    def get_outputs(self, include_bytecode=True):
        outputs = super().get_outputs(include_bytecode)
        if self.editable_mode:
            return outputs
        return outputs + [str(p) for name in SHIPPED
                          for p in Path(self.build_lib, PACKAGED, name).rglob("*")
                          if p.is_file()]


setup(cmdclass={"build_py": BuildPyWithResources})
