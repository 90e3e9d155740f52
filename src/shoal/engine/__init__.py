"""The simulation engine: Numba kernels, fixed-step RK4 integration of the closed loop, recording
and online metric accumulators.
"""
