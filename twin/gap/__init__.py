"""The sim-to-real gap diagnosis: where the twin and the tower disagree, which
unmodelled effect causes it, and how far the gap shrinks with it (plain numpy/scipy).

``diagnose(read_gap_data(path), params)`` is the whole of it; ``twin gap FILE`` the
command line, ``POST /api/gap`` the server's.
"""

from twin.gap.data import GapData, read_gap_data
from twin.gap.diagnose import Diagnosis, diagnose

__all__ = ["Diagnosis", "GapData", "diagnose", "read_gap_data"]
