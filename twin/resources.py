"""Where the twin's read-only files are: the configuration (``config/``) and the
dashboard (``web/``).

The repository's top-level ``config/`` and ``web/`` are the source of truth. A checkout
or an editable install reads them in place; a wheel carries a copy of both inside the
package (``twin/_resources/``, put there by ``setup.py`` at build time), found with
:mod:`importlib.resources`. ``$TWIN_CONFIG_DIR`` and ``$TWIN_WEB_DIR`` override either.

Nothing is ever written here: the server's data directory (``[storage] data_dir`` of
``server.toml``, relative to the working directory) and numba's cache (under the user's
cache directory, :mod:`twin`) live outside the package.
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
# the folder of the wheel's copies (setup.py writes them; keep the two names in step)
PACKAGED = "_resources"


def source_root() -> Path | None:
    """The checkout this package is imported from, or None for an installed wheel.

    A checkout has ``pyproject.toml`` and ``config/`` next to ``twin/``; site-packages
    has neither.
    """
    root = PACKAGE_DIR.parent
    if (root / "pyproject.toml").is_file() and (root / "config").is_dir():
        return root
    return None


def _packaged(name: str) -> Path:
    """The wheel's copy of the top-level folder ``name``, as a real directory."""
    res = files("twin").joinpath(PACKAGED, name)
    if not isinstance(res, Path) or not res.is_dir():
        raise FileNotFoundError(
            f"no {name}/ folder: twin is imported from {PACKAGE_DIR}, which is neither a "
            f"checkout nor an installed wheel with twin/{PACKAGED}/{name}/ (set "
            f"TWIN_{name.upper()}_DIR to a copy of the repository's {name}/)")
    return res


def _folder(name: str) -> Path:
    env = os.environ.get(f"TWIN_{name.upper()}_DIR")
    if env:
        return Path(env)
    root = source_root()
    return root / name if root is not None else _packaged(name)


def config_dir() -> Path:
    """The folder of parameter sets, scenarios and settings.

    ``$TWIN_CONFIG_DIR`` if set, else ``config/`` of the checkout, else the wheel's copy.
    Files in it name each other by relative path (a scenario's ``base``), so it is
    always a whole copy of ``config/``.
    """
    return _folder("config")


def web_dir() -> Path:
    """The dashboard's static files: ``$TWIN_WEB_DIR``, ``web/`` of the checkout, or the
    wheel's copy."""
    return _folder("web")


def import_root() -> Path:
    """The folder holding the ``twin`` package: what a child process needs on its path."""
    return PACKAGE_DIR.parent


def shown(path: str | Path) -> str:
    """``path`` as a message names it: relative to the checkout (``config/x.toml``), or
    to the wheel's copies (the same name), else as given."""
    path = Path(path)
    root = source_root() or PACKAGE_DIR / PACKAGED
    try:
        return str(path.resolve().relative_to(root))
    except ValueError:
        return str(path)
