"""The running twin on the bus: stream alignment (:mod:`twin.live.align`), one car's
twin (:mod:`twin.live.car`: sledge motion from its IMU, :mod:`twin.sim.sledge_motion`,
the model stepped on the measured forces, the residual), the zenoh runner
(:mod:`twin.live.runner`) and the sharded workers (:mod:`twin.live.worker`).

:mod:`twin.live.align` and :mod:`twin.live.car` are plain numpy; the runner, the workers
and the parameter announcements (:mod:`twin.live.params_bus`) touch zenoh.
"""
