# The shipped parameters with the uncertainty threshold on (docs/supervisor.md
# "Thresholds matched to the uncertainty"); the campaigns of this folder read it.
/**:
  ros__parameters:
    supervisor:
      uncertainty_threshold: true
