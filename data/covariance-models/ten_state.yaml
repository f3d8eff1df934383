# A 10-state model for the speed target (2 h at 10 Hz): a vehicle's position and velocity along one
# axis with a Gauss-Markov acceleration, a third-order shaping filter, two measurement errors
# (Gauss-Markov, random walk), a random-constant scale factor and a random-constant offset.
name: ten-state
step_s: 0.1
duration_s: 7200
states:
  - {name: p, unit: m, initial_sigma: 10}
  - {name: v, unit: m/s, initial_sigma: 1}
  - {name: a, unit: m/s^2}
  - {name: s1, unit: m}
  - {name: s2, unit: m/s}
  - {name: s3, unit: m/s^2}
  - {name: e_gm, unit: m}
  - {name: e_rw, unit: m/s, initial_sigma: 0.01}
  - {name: scale, unit: "1", initial_sigma: 0.01}
  - {name: offset, unit: m, initial_sigma: 1}
dynamics:
  - {type: integrator, state: p, of: v}
  - {type: integrator, state: v, of: a}
  - {type: gauss_markov, state: a, tau_s: 20, sigma: 0.5}
  - {type: shaping_filter, states: [s1, s2, s3], denominator: [0.15, 0.0075, 0.000125], psd: 1.0e-6}
  - {type: gauss_markov, state: e_gm, tau_s: 30, sigma: 0.2}
  - {type: random_walk, state: e_rw, psd: 1.0e-6}
  - {type: random_constant, state: scale}
  - {type: random_constant, state: offset}
measurements:
  - {name: position, unit: m, rate_hz: 1, of: {p: 1, e_gm: 1, offset: 1}, sigma: 0.5}
  - {name: speed, unit: m/s, rate_hz: 10, of: {v: 1, e_rw: 1}, sigma: 0.02}
  - {name: signal, unit: m, rate_hz: 10, of: {s1: 1, s2: 1, scale: 10}, sigma: 0.05}
  - {name: accel, unit: m/s^2, rate_hz: 10, of: {a: 1}, sigma: 0.05}
