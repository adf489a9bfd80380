"""How many frequencies the solver solves together: BLOCK, importable without numba.

Results are grouping-dependent in the last bits (batched kernels), so callers that split a sweep
(the coordinator's chunks) use multiples of BLOCK to stay bitwise equal to one in-process solve.
Long tracks use a smaller power-of-two block (it divides BLOCK, so the same alignment holds) to
keep the working set near BLOCK_NODE_FREQUENCIES node-frequencies.
"""

BLOCK = 256
BLOCK_NODE_FREQUENCIES = 1 << 19
