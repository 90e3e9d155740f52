"""TEMPORARY stand-ins for the wind and wave kernels until their modules land (lead's dev)."""

import numpy as np

from shoal.engine.jit import kernel

WIND_SIZE = 1
WAVE_VESSEL_SIZE = 1
WAVE_COMPONENT_SIZE = 6


def wind_vector(wind, hull):
    return np.zeros(WIND_SIZE)


def wave_vector(waves, hull):
    return np.zeros(WAVE_VESSEL_SIZE)


@kernel
def wind_load(w, speed, direction, psi, u, v):
    return 0.0, 0.0, 0.0


@kernel
def wave_load(wv, comps, t, x, y, psi):
    return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
