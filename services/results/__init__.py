"""Results documents read, analysed, plotted and tabulated."""
