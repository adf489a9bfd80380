"""railsweep core: pure numerics of the Liu-Wu-Li (2009) track-absorber model (SI, no I/O)."""
