"""railsweep core: pure numerics of the Liu-Wu-Li (2009) compound track-absorber model (SI units, no I/O)."""
