"""The fuzz corpus of issue 12: cases (corpus.py), how each is run and judged (oracle.py).

The fast subset runs in the test suite (test_fuzz_fast.py); the long run is tools/fuzz.py.
"""
