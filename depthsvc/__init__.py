"""depthsvc package."""
