# The calibrated thresholds alone (theta_i + a_i e_y + b_i e_u), without the uncertainty
# threshold and its tracking that are on by default: the monitor before this version,
# for side-by-side campaigns (docs/supervisor.md "Thresholds matched to the uncertainty").
/**:
  ros__parameters:
    supervisor:
      uncertainty_threshold: false
