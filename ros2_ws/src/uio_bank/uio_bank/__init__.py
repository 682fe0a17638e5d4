"""Unknown input observer synthesis, analysis and the residual bank (m + p + 2 observers)."""
