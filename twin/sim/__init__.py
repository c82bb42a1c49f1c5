"""Simulation of the car model: a fixed-step stepper for streams (:mod:`twin.sim.stepper`),
the exponential integrator the twin runs (:mod:`twin.sim.exponential`), adaptive batch
runs for reference (:mod:`twin.sim.batch`), and the sledge's motion estimated from its
IMU, the twin's input (:mod:`twin.sim.sledge_motion`)."""
