# The shipped parameters with the uncertainty threshold and the model_mismatch
# hypothesis on (the mismatch sweep of this folder).
/**:
  ros__parameters:
    supervisor:
      uncertainty_threshold: true
      mismatch_hypothesis: true
