"""Unknown input observer synthesis, analysis and the eight-observer residual bank."""
