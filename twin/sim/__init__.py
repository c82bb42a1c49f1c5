"""Simulation of the car model: a fixed-step stepper for streams (:mod:`twin.sim.stepper`)
and adaptive batch runs for reference (:mod:`twin.sim.batch`)."""
