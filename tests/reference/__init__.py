"""Plain-numpy reference implementations (oracles) of the numba kernels.

The production code runs only the kernels; these are the numpy formulations they fused,
kept so that tests (and tools/perf_filter.py's oracle row) can run the same computation
both ways and compare.
"""
