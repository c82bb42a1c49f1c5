"""The running twin: stream alignment, sledge motion from its IMU, stepping, residuals.

:mod:`twin.live.sledge_motion`, :mod:`twin.live.align` and :mod:`twin.live.car` are
plain numpy/scipy; only :mod:`twin.live.runner` touches zenoh.

Work in progress (issue 5): the zenoh runner is not written yet, and on the demo
scenario the residual is not yet at the sensor-noise floor near the frame's resonances
(about 0.03 m/s^2 rms in x and z with noise-free sensors, against 0.008 m/s^2 from the
sensor noise alone): the sledge-motion estimate is the suspect (see sledge_motion).
"""
