"""The sea around the vessels: ocean current, wind and waves.

Each module gives a validated model (a frozen dataclass) that makes its seeded
realisation for one run (time series on a grid, or wave components) and the compiled
load function the engine calls in its plant derivative:

- :mod:`shoal.environment.processes`: seeded random processes (first-order Gauss-Markov);
- :mod:`shoal.environment.current`: constant or slowly varying current (relative velocity);
- :mod:`shoal.environment.wind`: wind speed and direction, gusts, Isherwood (1972) and
  Blendermann (1994) loads;
- :mod:`shoal.environment.waves`: wave spectra, seeded components, first-order
  Froude-Krylov loads and the second-order mean drift.

Directions follow one convention throughout: an angle in the earth frame (north-east-down)
measured from north (x) towards east (y), giving the direction a current, wind or wave
travels **towards**.
"""
