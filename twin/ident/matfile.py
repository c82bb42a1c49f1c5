"""Frequency responses as a MATLAB file for System Identification Toolbox's ``idfrd``.

``twin ident frf FILE --mat OUT.mat`` writes (``scipy.io.savemat``, MATLAB 5 format):

=============  ===================  =====================================================
variable       shape                meaning
=============  ===================  =====================================================
``R``          ny x nu x nf         complex response, (m/s^2)/N: output i over input j at
                                    frequency k, idfrd's ``ResponseData`` layout
``w``          nf x 1               frequencies, rad/s (idfrd's unit)
``f_hz``       nf x 1               the same frequencies, Hz
``Ts``         1 x 1                sample time of the recording, s
``coherence``  ny x nu x nf         magnitude-squared coherence of each point, 0..1
``stderr``     ny x nu x nf         standard error of |R|, (m/s^2)/N
``InputName``  nu cell              ``f<actuator>_e<experiment>``: one input per experiment
``InputUnit``  nu cell              ``N``
``OutputName`` ny cell              ``cabin_ax``, ``cabin_ay``, ``cabin_az``
``OutputUnit`` ny cell              ``m/s^2``
``amplitude_N``  1 x nu             force amplitude of each experiment, N
=============  ===================  =====================================================

Each experiment (one actuator at one amplitude) is one input column; the frequency
vector is the union of the experiments' steps, and an experiment without a step at a
frequency has NaN there (idfrd keeps NaN as a missing point). In MATLAB::

    S = load('OUT.mat');
    G = idfrd(S.R, S.w, S.Ts, 'InputName', cellstr(S.InputName), ...
              'OutputName', cellstr(S.OutputName), 'InputUnit', cellstr(S.InputUnit), ...
              'OutputUnit', cellstr(S.OutputUnit));

``Ts`` is the recording's sample time as asked of a measured FRF; the correlation
estimates the continuous plant at each step's exact frequency, so
``idfrd(S.R, S.w, 0)`` (continuous time) is the same data without the Nyquist limit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twin.errors import InputError, output_path

OUTPUT_UNIT = "m/s^2"
INPUT_UNIT = "N"


def frf_arrays(responses) -> dict:
    """The variables of the MATLAB file (see the module doc) from a list of Response."""
    if not responses:
        raise InputError("no frequency responses to write")
    f_hz = np.unique(np.concatenate([r.f_hz for r in responses]))
    ny, nu, nf = len(responses[0].channels), len(responses), f_hz.size
    R = np.full((ny, nu, nf), np.nan + 1j * np.nan)
    coh = np.full((ny, nu, nf), np.nan)
    se = np.full((ny, nu, nf), np.nan)
    for j, r in enumerate(responses):
        k = np.searchsorted(f_hz, r.f_hz)
        R[:, j, k] = r.G.T
        se[:, j, k] = r.stderr.T
        if r.coherence is not None:
            coh[:, j, k] = r.coherence.T
    fs = {r.fs_hz for r in responses}
    if len(fs) != 1 or not np.isfinite(next(iter(fs))):
        raise InputError(f"responses with unknown or differing sampling rates {sorted(fs)}")
    return {"R": R, "w": (2 * np.pi * f_hz)[:, None], "f_hz": f_hz[:, None],
            "Ts": 1.0 / next(iter(fs)), "coherence": coh, "stderr": se,
            "InputName": _cell([f"f{r.actuator}_e{r.experiment}" for r in responses]),
            "InputUnit": _cell([INPUT_UNIT] * nu),
            "OutputName": _cell([f"cabin_{c}" for c in responses[0].channels]),
            "OutputUnit": _cell([OUTPUT_UNIT] * ny),
            "amplitude_N": np.array([[r.amplitude_N for r in responses]])}


def _cell(names: list[str]) -> np.ndarray:
    """A MATLAB cell array of strings (an object array is written as a cell)."""
    out = np.empty((len(names), 1), dtype=object)
    out[:, 0] = names
    return out


def write_mat(responses, path: str | Path) -> Path:
    """Write the responses as ``path`` for ``idfrd`` (see the module doc).

    Raises
    ------
    InputError
        When the folder of ``path`` does not exist or the file cannot be written.
    """
    from scipy.io import savemat

    path = output_path(path)
    try:
        savemat(path, frf_arrays(responses), do_compression=True, oned_as="column")
    except OSError as exc:
        raise InputError(f"{path}: cannot write ({exc.strerror})") from None
    return path
