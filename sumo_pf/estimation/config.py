"""One configuration of the particle filter, shared by the CLI and the Python API.

Why one object: the recommended configuration used to be applied at four call sites under
different conditions, so ``estimate()`` from Python and ``sumo-pf estimate`` gave different
drivers on the same window. Now every caller starts from :func:`default_config` and changes
fields on it, and :func:`sumo_pf.estimation.pf.estimate.estimate_observations` is the one
place that turns a configuration into a model and a filter run.

The default mode's recommended configuration: a few seconds (or a minute) of car following
rarely identify the IDM's a_max and b_pref (their posterior means then drift with the
prior), so they are fixed at Treiber and Kesting's textbook values (1.0 and 1.5 m/s^2) and
v_des, tau, d_min and sigma are estimated. Most drivers never drive freely in a short
window, so v_des gets a prior relative to the driver's own observed speed (-2 .. +8 m/s)
instead of a flat 5-45 m/s. The likelihood is the clamped (censored) one: the noisy
acceleration is clipped at a_max and the v_des cap, as SUMO clips it.

Provenance, honestly: these values were first chosen by hand, with no recorded run, on
data that is now EVALUATION data (closed-loop prediction on the I-80 Coifman-Li scenes of
16:00-16:15 and spacing error on pairs of all three I-80 periods). They are now re-checked
on DEVELOPMENT pairs only (I-80 17:00-17:30, :mod:`sumo_pf.data.split`) by two committed,
re-runnable tools: ``tools/tune_config.py`` (a flat v_des prior, all six parameters, a_max
and b_pref at the model's own defaults; particle counts and final moves listed, not
eligible) and ``tools/compare_likelihood.py`` (clamped against the paper's plain
Gaussian and the latent clamp indicator ``auto``, in the recommended configuration and
with all six parameters). Neither found an alternative whose paired improvement in
second-half spacing RMSE has a 90 % interval wholly below zero, so the values stay
(``tools/tune_config.txt``, ``tools/compare_likelihood.txt``; the evaluation numbers there
were measured after the choice and fed nothing back).

This module imports nothing heavy: the CLI reads its defaults to print them in ``--help``.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any, Mapping, Sequence

from sumo_pf.errors import InputError

MODES: tuple[str, ...] = ("default", "paper")
#: what the default mode can estimate, in the order of the drivers table's columns (the
#: same as ``sumo_pf.estimation.pf.model.ALL_PARAMS``; repeated here so ``--help`` needs
#: no numpy, and a test checks they agree)
ESTIMABLE: tuple[str, ...] = ("v_des", "tau", "d_min", "a_max", "b_pref", "sigma")
#: what the default mode estimates unless told otherwise
RECOMMENDED_PARAMS: tuple[str, ...] = ("v_des", "tau", "d_min", "sigma")
#: the values of the parameters the recommended configuration does not estimate
RECOMMENDED_FIXED: Mapping[str, float] = {"v_des": 30.0, "tau": 1.0, "d_min": 2.0,
                                          "a_max": 1.0, "b_pref": 1.5, "sigma": 0.5}
#: v_des prior relative to the driver's observed speed (m/s)
RECOMMENDED_V_DES_PRIOR: tuple[float, float] = (-2.0, 8.0)
#: the filter model's own fixed values (IDM's default preset, sigma 0.5): what a caller who
#: names the parameters to estimate gets for the others (``sumo_pf.estimation.pf.model.
#: FIXED_DEFAULTS``; repeated so this module needs no numpy, and a test checks they agree)
MODEL_FIXED: Mapping[str, float] = {"v_des": 30.0, "tau": 1.0, "d_min": 2.0, "a_max": 3.0,
                                    "b_pref": 2.0, "sigma": 0.5}

#: the default mode's acceleration-noise laws (``sumo_pf.estimation.pf.model.NOISES``;
#: repeated so this module needs no numpy, and a test checks they agree)
NOISES: tuple[str, ...] = ("iid", "ar1")
#: the noise of the recommended configuration (``sumo-pf estimate``, ``export-vtypes``'s
#: input): the paper's iid noise. Driver memory (``"ar1"``) is what PREDICTION needs
#: (:data:`PREDICTION_NOISE`) but not what an estimate for SUMO types should carry: a vType
#: cannot hold memory, in 3 s windows memory absorbs what tau and sigma explain (estimable
#: share 0.46 -> 0.13 on development windows, ``tools/memory_identification.txt``), and
#: the AR(1) kernel costs ~2.6x the iid one (the 15-minute scale goal is measured on iid)
RECOMMENDED_NOISE = "iid"
#: the noise of the prediction model ``idm-pf`` (``sumo-pf run``/``bench``, the Python
#: ``predict``): driver memory, gated (:data:`PREDICTION_MEMORY_GATE`). History: the
#: development pairs (``tools/tune_memory.txt``: smooth reconstructed trajectories) preferred
#: ar1, the whole synthetic scenes (``tools/tune_scene.txt``: video-like correlated position
#: noise) iid; ``tools/tune_prediction.txt`` shows the noise is why (the pairs with devsynth's
#: noise prefer iid too) and chose memory where the i.i.d. sigma is at most 1.5 m/s^2: pairs
#: -0.104 m [-0.122, -0.087] against iid, devsynth -0.103 m [-0.274, +0.056], no |dv| bin
#: worse. ``noise="iid"`` / ``"ar1"`` given explicitly: that noise alone, no gate
PREDICTION_NOISE = "ar1"
#: the prediction model's other choices (``tools/tune_prediction.py`` on the development pairs
#: and devsynth): a factor on each driver's estimated rho (driver memory only, 1 = as
#: estimated), a cap on v_des of ``v_des_cap`` m/s above the highest speed of the driver's
#: history (None = the posterior mean as it is), and an upper end of sigma's prior for the
#: prediction's estimate (None = the recommended prior, :data:`sumo_pf.estimation.pf.model.
#: PARAM_BOUNDS`)
PREDICTION_RHO_SCALE = 1.0
PREDICTION_V_DES_CAP: float | None = None
PREDICTION_SIGMA_MAX: float | None = None
#: gated driver memory: with a number g, idm-pf estimates each target with both noises and
#: keeps the memory (the ar1 estimate and its t0 deviation) only for a target whose i.i.d.
#: sigma is at most g m/s^2, the i.i.d. estimate otherwise (None = one estimate, the noise
#: above). Why: a history whose accelerations are mostly position noise (video tracking)
#: shows a large i.i.d. sigma, and there the AR(1) deviation carries that noise forward
PREDICTION_MEMORY_GATE: float | None = 1.5

#: fields that only the default mode reads (``params`` is checked by each mode itself)
DEFAULT_MODE_ONLY: tuple[str, ...] = ("v_des_prior", "fixed_values", "meas_std", "meas_floor",
                                      "shrink", "bounds", "move", "n_moves", "final_moves",
                                      "likelihood", "noise", "final_move")
#: the final sweeps' kinds (``sumo_pf.estimation.pf.filter.FINAL_MOVES``; repeated so this
#: module needs no numpy, and a test checks they agree)
FINAL_MOVES: tuple[str, ...] = ("rw", "independent", "mixed", "delayed")
#: the default mode's likelihoods (``sumo_pf.estimation.pf.model.LIKELIHOODS``; repeated so
#: this module needs no numpy, and a test checks they agree): ``"clamped"`` (SUMO's upper
#: clamps of the noisy acceleration), ``"plain"`` (the paper's, none), ``"auto"`` (a latent
#: per-driver clamp indicator, prior P(clamped) 0.5, estimated with the rest)
LIKELIHOODS: tuple[str, ...] = ("clamped", "plain", "auto")
#: ``final_moves="auto"``: the number of final sweeps by the number of IDM parameters
#: estimated (rho and the clamp indicator not counted), (at most this many, sweeps).
#: Why: the recommended four keep the 3 sweeps they were checked with (their cost and bits
#: stay); all six need ~10 random-walk sweeps for their 90 % intervals to cover
#: (docs/calibration.md, tools/calibrate_tune.txt)
AUTO_FINAL_MOVES: tuple[tuple[int, int], ...] = ((4, 3), (6, 10))
#: fields that only the paper mode reads
PAPER_MODE_ONLY: tuple[str, ...] = ("free_road",)


#: processes ``sumo-pf estimate --workers`` / ``estimate(workers=)`` filter the blocks of
#: drivers in (the result does not depend on it: not a FilterConfig field)
DEFAULT_WORKERS = 1


@dataclass(frozen=True)
class FilterConfig:
    """Everything that decides a particle filter's result, except the data and the seed.

    Both modes: ``mode`` and ``n_particles`` (per driver). Default mode: ``params`` to
    estimate (None = all six, uniform priors on the model's bounds, overridden per name by
    ``bounds``), ``v_des_prior`` (lo, hi) relative to the driver's observed speed or None,
    ``fixed_values`` of the parameters not estimated, the position noise ``meas_std`` (m,
    or ``"auto"``: per driver from the data, at least ``meas_floor``), Liu-West's discount
    ``shrink``, the rejuvenation ``move`` (``"model"``: Liu-West; ``"mh"``: ``n_moves``
    Metropolis moves per resampling) and ``final_moves`` Metropolis moves over the whole
    window after the last step. Paper mode: ``free_road`` (``"idm"``, or ``"linear"``:
    the reference code's a = v_des - v).
    """

    mode: str = "default"
    n_particles: int = 500
    params: tuple[str, ...] | None = RECOMMENDED_PARAMS
    v_des_prior: tuple[float, float] | None = RECOMMENDED_V_DES_PRIOR
    fixed_values: Mapping[str, float] = field(default_factory=lambda: dict(RECOMMENDED_FIXED))
    meas_std: float | str = "auto"
    meas_floor: float = 0.03
    shrink: float = 0.8
    bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    move: str = "model"
    n_moves: int = 3
    #: an int, or ``"auto"``: by the number of parameters estimated (:data:`AUTO_FINAL_MOVES`,
    #: :attr:`n_final_moves`)
    final_moves: int | str = "auto"
    free_road: str = "idm"
    #: default mode: ``"clamped"`` (SUMO's upper clamps of the noisy acceleration, the
    #: censored likelihood), ``"plain"`` (a = IDM + N(0, sigma^2), lower clamps only) or
    #: ``"auto"`` (each driver clamped or not, a latent indicator estimated per driver:
    #: the drivers table's ``clamp_mean`` = P(clamped); docs/calibration.md). clamped is
    #: the default for the recommended configuration and ``--params all`` alike: neither
    #: other beat it on development pairs (tools/compare_likelihood.txt)
    likelihood: str = "clamped"
    #: default mode: the acceleration noise, ``"iid"`` (the paper's, a = IDM + N(0,
    #: sigma^2) each step independently) or ``"ar1"`` (driver memory: the deviation from
    #: the IDM persists with a per-driver one-second correlation ``rho``, estimated;
    #: docs/method.md "Driver memory", chosen or not by ``tools/tune_memory.py``)
    noise: str = "iid"
    #: default mode: the kind of the ``final_moves`` sweeps (``sumo_pf.estimation.pf.filter.
    #: final_sweeps``: ``"rw"`` random walk, ``"independent"`` proposals from a fit to the
    #: re-scored posterior, ``"mixed"`` the two alternating, ``"delayed"`` random walk
    #: with delayed acceptance)
    final_move: str = "rw"

    def __post_init__(self) -> None:
        if self.final_move not in FINAL_MOVES:
            raise InputError(f"final_move must be one of {', '.join(FINAL_MOVES)}, not {self.final_move!r}")
        if self.final_move != "rw" and self.noise == "ar1":
            raise InputError(f"final_move {self.final_move!r} has sweeps for noise 'iid' only; "
                             "use final_move 'rw' with noise 'ar1'")
        if self.params is not None:  # a list is fine to pass; store the immutable form
            object.__setattr__(self, "params", tuple(self.params))
        if self.likelihood not in LIKELIHOODS:
            raise InputError(f"likelihood must be one of {', '.join(LIKELIHOODS)}, not {self.likelihood!r}")
        fm = self.final_moves
        if fm != "auto" and (isinstance(fm, (bool, str)) or not isinstance(fm, int) or fm < 0):
            raise InputError(f"final_moves must be 'auto' or an integer >= 0, not {fm!r}")

    @property
    def n_final_moves(self) -> int:
        """The number of final sweeps: ``final_moves``, or for ``"auto"`` the rule of
        :data:`AUTO_FINAL_MOVES` on the number of IDM parameters estimated."""
        if self.final_moves != "auto":
            return int(self.final_moves)
        n = len([p for p in (self.params or ESTIMABLE) if p in ESTIMABLE])
        return next(k for most, k in AUTO_FINAL_MOVES if n <= most)

    def with_(self, **changes: Any) -> "FilterConfig":
        """A copy with ``changes`` (field names) applied; an unknown name is an InputError."""
        known = {f.name for f in fields(self)}
        bad = sorted(set(changes) - known)
        if bad:
            raise InputError(f"unknown filter setting(s) {', '.join(bad)}; known: "
                             f"{', '.join(sorted(known))}")
        return replace(self, **changes)

    def unused_settings(self) -> list[str]:
        """The fields set away from their mode's defaults that this mode does not read:
        a setting silently ignored would look like a result of it."""
        if self.mode == "paper":
            base, names = default_config("paper"), DEFAULT_MODE_ONLY
        else:
            base, names = FilterConfig(), PAPER_MODE_ONLY
        return [n for n in names if getattr(self, n) != getattr(base, n)]


def chosen_params_config(params: Sequence[str] | None, **changes: Any) -> FilterConfig:
    """The default mode estimating exactly ``params`` (None = all six) with flat priors,
    the others at the model's own fixed values (:data:`MODEL_FIXED`) and the model's own
    iid noise (so no rho is estimated beside the named parameters): the meaning of
    naming the parameters (``sumo-pf estimate --params``, ``ParticleFilterIDM(params=)``),
    which leaves the recommended configuration's choices behind as a whole."""
    return default_config(**{"params": tuple(params) if params else None, "v_des_prior": None,
                             "fixed_values": dict(MODEL_FIXED), "noise": "iid", **changes})


def default_config(mode: str = "default", **changes: Any) -> FilterConfig:
    """The recommended configuration of ``mode`` (``"default"`` or ``"paper"``), with
    ``changes`` applied (any :class:`FilterConfig` field)."""
    base = FilterConfig(mode=mode, noise=RECOMMENDED_NOISE) if mode != "paper" else FilterConfig(
        mode=mode, params=None, v_des_prior=None, fixed_values={})
    return base.with_(**changes) if changes else base
