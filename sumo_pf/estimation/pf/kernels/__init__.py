"""Fused numba kernels of the particle filter's hot loop, one module per concern.

* :mod:`.ekf`: the default model's EKF step and whole-window re-run (KalmanIDMModel);
* :mod:`.filter_pass`: its whole filter pass (EKF, weights, systematic resampling,
  Liu-West) in one call, fused per step (KalmanIDMModel.run_window);
* :mod:`.moves`: its Liu-West and Metropolis moves in logit space;
* :mod:`.paper`: the paper model's step and dithering (PaperModel);
* :mod:`.weights`, :mod:`.resampling`, :mod:`.sums`: log weights, the inverse CDF,
  row gathers, and the four-way sums they share.

Why kernels: one step of the default model is ~60 numpy passes over (V, N) arrays, each a
trip through memory; fused per particle it is one pass in registers (measured ~10x). The
numpy formulation each kernel replaces is kept as a test oracle (``tests/reference``);
tests check agreement to 1e-12 on the same inputs. The IDM inside them is
:mod:`sumo_pf.models.idm` in fused form (its constants imported from there; numba freezes
module globals into compile-time constants). Where a kernel needs normal or uniform draws
it takes the caller's numpy Generator: numba runs numpy's own algorithms on the same bit
generator, so it draws the very numbers, in the same order, that the numpy formulation
draws (at ~3 instead of ~11 ns a normal). Bounded integers are drawn as arrays
(``rng.integers(0, n, size=k)``: numba's scalar draw allocates a one-element array, ~40 ns;
the array fill runs the same Lemire draws at ~3 ns each, the same numbers as numpy's).

Speed comes from keeping every particle loop vectorised (tools/perf_filter.py): each loop is
short and call-free (:mod:`sumo_pf.estimation.pf.vmath` replaces libm's exp, log and erfc;
random draws get loops of their own), sums use four partial sums, and (P, N)
parameter-major buffers keep the loops contiguous. Check a change with the benchmark: a
loop that silently stops vectorising (as the paper step's did next to its random draws,
its NaN-propagating clamps turning into mispredicted branches) costs 2x with no other sign.
"""
