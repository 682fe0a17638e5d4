# The uncertainty threshold with on-line tracking of the stiffness and damping scale
# errors (RLS, 2 s forgetting, frozen during alarm episodes): the bound is then that of
# the tracking error. These are the shipped defaults since tracking became the default
# (kept so that specs naming this overlay run as before); `calibrated_thresholds.yaml`
# turns it off.
/**:
  ros__parameters:
    supervisor:
      uncertainty_threshold: true
      uncertainty_tracking_time_constant_s: 2.0
      uncertainty_stiffness_bound: 0.02
      uncertainty_damping_bound: 0.02
