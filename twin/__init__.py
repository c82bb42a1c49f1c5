"""Digital twin of the rope-free MULTI elevator car (thyssenkrupp test tower, Rottweil).

The core libraries (``twin.model``, ``twin.sim``, ``twin.comfort``) are plain numpy/scipy:
they import nothing from the bus, the server or the 3D view.
"""

__version__ = "0.1.0"
