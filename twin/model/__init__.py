"""The MULTI car's model: closed-chain multibody mechanics (eq. 1 to 6) and the PMLSM
actuator electrics (eq. 7 to 10). Plain numpy/scipy/numba; no bus, web or 3D imports."""
