# The shipped parameters without the uncertainty-matched thresholds and tracking
# (docs/supervisor.md): the compiled chain then runs the whole supervisor (a 40 s run in
# ~40 ms instead of ~2 s on the per-sample path), with the wrong names outside +-5 %
# stiffness that docs/evaluation.md measures. For fast campaigns: `parameters:` this file.
/**:
  ros__parameters:
    supervisor:
      uncertainty_threshold: false
