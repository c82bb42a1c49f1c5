"""Digital twin of the rope-free MULTI elevator car (thyssenkrupp test tower, Rottweil).

The core libraries (``twin.model``, ``twin.sim``, ``twin.comfort``) are plain numpy/scipy:
they import nothing from the bus, the server or the 3D view.
"""

import hashlib
import os
from pathlib import Path

__version__ = "0.1.0"

# The compiled model's sources. numba's own cache (cache=True) checks only the file of
# the function it compiles, so a stepper in twin/sim would keep calling a stale compiled
# model after an edit of twin/model/multibody.py; a cache directory named by the hash of
# all of them cannot go stale.
_COMPILED_SOURCES = ("model/layout.py", "model/multibody.py", "model/pmlsm.py",
                     "model/vec.py", "sim/rk4.py", "sim/exponential.py",
                     "live/sledge_motion.py", "gap/linear_twin.py")


def _numba_cache_dir() -> str:
    here = Path(__file__).resolve().parent
    digest = hashlib.sha1()
    for name in _COMPILED_SOURCES:
        digest.update((here / name).read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return str(base / "multi-twin" / "numba" / digest.hexdigest()[:16])


os.environ.setdefault("NUMBA_CACHE_DIR", _numba_cache_dir())
