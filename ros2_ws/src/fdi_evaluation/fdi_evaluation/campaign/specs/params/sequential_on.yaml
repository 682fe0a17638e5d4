# The shipped parameters with the sequential test (CUSUM) on (docs/supervisor.md
# "Sequential test"); its constants come from the shipped calibration files.
/**:
  ros__parameters:
    supervisor:
      sequential_test: true
