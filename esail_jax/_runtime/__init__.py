"""The runtime: float64, the compilation cache, signals, progress, dependency compatibility."""
