# Double integrator (position, velocity) with a white-noise acceleration, position measured at 1 Hz.
name: double-integrator
step_s: 1.0
duration_s: 2000
states:
  - {name: p, unit: m, initial_sigma: 100}
  - {name: v, unit: m/s, initial_sigma: 10}
dynamics:
  - {type: integrator, state: p, of: v}
  - {type: random_walk, state: v, psd: 0.01}     # acceleration PSD 0.01 m^2/s^3
measurements:
  - {name: position, unit: m, rate_hz: 1, of: {p: 1}, sigma: 2.0}
