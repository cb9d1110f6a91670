"""The runtime: float64, the compilation cache, XLA:CPU's threads, signals, progress, dependency compatibility."""
