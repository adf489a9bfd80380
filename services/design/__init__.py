"""Design studies: quantities of a solved variant, and the optimise / calibrate drivers."""
