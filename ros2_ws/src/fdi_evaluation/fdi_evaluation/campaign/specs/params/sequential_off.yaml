# The shipped parameters with the sequential test (CUSUM) off, as shipped: campaign
# `sequential` compares it with sequential_on.yaml. Keys not here come from the shipped file.
/**:
  ros__parameters:
    supervisor:
      sequential_test: false
