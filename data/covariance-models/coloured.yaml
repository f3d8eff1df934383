# A third-order shaping filter observed through the sum of two of its states, with a first-order
# Gauss-Markov measurement error (coloured noise as an added state) and a white sample noise.
# 10 Hz for 2 hours. See docs/covariance.md.
name: coloured-noise
step_s: 0.1
duration_s: 7200
states:
  - {name: s1, unit: m}          # stationary start: sigma from the filter's own dynamics
  - {name: s2, unit: m/s}
  - {name: s3, unit: m/s^2}
  - {name: e, unit: m}           # the measurement's coloured error
dynamics:
  # (s + 0.005)^3 = s^3 + 0.015 s^2 + 7.5e-5 s + 1.25e-7 (time constant 200 s), driven by white noise
  # of PSD 1.6e-11 m^2/s^5: stationary sigma of s1 = sqrt(3 psd / (16 * 0.005^5)) = 0.98 m
  - {type: shaping_filter, states: [s1, s2, s3], denominator: [0.015, 7.5e-5, 1.25e-7], psd: 1.6e-11,
     output: signal, numerator: [1.0]}
  - {type: gauss_markov, state: e, tau_s: 60, sigma: 0.2}
measurements:
  - name: y
    unit: m
    rate_hz: 10
    of: {s1: 1, s2: 1, e: 1}
    sigma: 0.05
outputs:
  - {name: sum, of: {s1: 1, s2: 1}, unit: m}
