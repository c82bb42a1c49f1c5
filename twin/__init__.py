"""Digital twin of the rope-free MULTI elevator car (thyssenkrupp test tower, Rottweil).

The core libraries (``twin.model``, ``twin.sim``, ``twin.comfort``) are plain numpy/scipy:
they import nothing from the bus, the server or the 3D view.
"""

import contextlib
import hashlib
import os
import stat
import tempfile
from pathlib import Path

__version__ = "0.1.0"

# The compiled model's sources. numba's own cache (cache=True) checks only the file of
# the function it compiles, so a stepper in twin/sim would keep calling a stale compiled
# model after an edit of twin/model/multibody.py; a cache directory named by the hash of
# all of them cannot go stale.
_COMPILED_SOURCES = ("model/layout.py", "model/multibody.py", "model/pmlsm.py",
                     "model/vec.py", "sim/rk4.py", "sim/exponential.py",
                     "sim/sledge_motion.py", "gap/linear_twin.py")


def _numba_cache_dir() -> str:
    here = Path(__file__).resolve().parent
    digest = hashlib.sha1()
    for name in _COMPILED_SOURCES:
        digest.update((here / name).read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "multi-twin"
    if not _writable(base):
        # no writable home (a service user): numba would write into the package's own
        # __pycache__ (site-packages) where it can, and fail where it cannot
        base = _private_temp_dir()
    return str(base / "numba" / digest.hexdigest()[:16])


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def _private_temp_dir() -> Path:
    """This user's folder in the temp dir; a fresh one if another user could write the
    usual one (numba's cache files are pickles: whoever writes them runs code here)."""
    folder = Path(tempfile.gettempdir(), f"multi-twin-{os.getuid()}")
    with contextlib.suppress(FileExistsError):
        folder.mkdir(mode=0o700)
    st = folder.lstat()
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o077:
        return Path(tempfile.mkdtemp(prefix="multi-twin-"))
    return folder


os.environ.setdefault("NUMBA_CACHE_DIR", _numba_cache_dir())
