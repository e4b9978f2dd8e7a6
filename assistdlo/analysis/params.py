"""Study-analysis parameters: the protocol, the elastica calibration, the statistics
(sections ``[study]``, ``[elastica]``, ``[analysis]``).

Section dataclasses of :mod:`assistdlo.params` (base layer: this module imports only
:mod:`assistdlo.paramspec`); :func:`assistdlo.params.load_params` builds and checks them.
"""

from __future__ import annotations

from dataclasses import dataclass

from assistdlo.paramspec import P

__all__ = ["AnalysisParams", "ElasticaParams", "StudyParams"]


@dataclass(frozen=True)
class StudyParams:
    """The user-study protocol (paper: 'Task and Procedure')."""

    time_limit_s: float = P(180.0, "s", "paper", "a trial fails past this time", gt=0)
    safety_stops_for_failure: int = P(3, "-", "paper", "this many safety stops fail a trial", ge=1)
    modes: tuple[str, ...] = P(
        ("PT", "VA", "SA-LB", "SA-CBF"), "-", "paper", "the four control conditions, PT the reference"
    )
    ropes: tuple[str, ...] = P(
        ("Green", "Blue", "Red", "Orange"), "-", "paper", "the ropes of the study, in the paper's order"
    )
    alpha: float = P(0.05, "-", "paper", "family-wise significance level (Holm)", gt=0, lt=1)


@dataclass(frozen=True)
class ElasticaParams:
    """Heavy-elastica cantilever calibration (paper: 'DLO Specifications')."""

    g_m_per_s2: float = P(9.80665, "m/s^2", "ours", "standard gravity", gt=0)
    k_min: float = P(1e-3, "-", "ours", "smallest K of the lookup table (nearly straight)", gt=0)
    k_max: float = P(1e4, "-", "ours", "largest K of the lookup table (nearly vertical)", gt=0)
    k_count: int = P(200, "-", "ours", "log-spaced K samples in the table", ge=2)
    bvp_tol: float = P(
        1e-6, "-", "ours",
        "solve_bvp residual tolerance on the scaled state (all components O(1)): "
        "b/L to ~1e-7 relative vs shooting and a 200-K table in ~1.3 s; 1e-9 gives 1e-11 at 10x the cost",
        gt=0,
    )
    bvp_max_nodes: int = P(20000, "-", "ours", "solve_bvp mesh limit (the K=1e4 clamp layer needs a few hundred)", ge=1)
    bvp_presplit: float = P(
        0.7, "-", "ours",
        "continuation splits intervals whose rms residual exceeded this fraction of bvp_tol "
        "before the next K: one Newton solve per K instead of two at large K (~25% faster build)",
        gt=0, le=1,
    )
    guess_nodes: int = P(
        161, "-", "ours", "s mesh (clustered at the clamp, s = t^2) of the stored initial guesses",
        ge=2,
    )
    continuation_per_decade: int = P(
        8, "-", "ours", "continuation steps per decade of K when solving one K from scratch",
        ge=1,
    )
    shoot_rtol: float = P(1e-12, "-", "ours", "solve_ivp rtol (atol 1e-2 x) of the shooting method", gt=0)
    inverse_rtol: float = P(
        1e-10, "-", "ours", "Newton refinement of the inverse stops when the log K step is below this",
        gt=0,
    )
    inverse_max_iter: int = P(
        8, "-", "ours", "Newton steps of the inverse (each one BVP solve; 2-3 usually suffice)",
        ge=1,
    )
    warn_k_small: float = P(
        0.5, "-", "ours",
        "warn below this K: 1 - b/L < 2.2e-3 (b/L = 1 - K^2/112 to 1%), so a 1 mm error in "
        "b_proj at L_free = 0.5 m moves EI by ~50%",
        gt=0,
    )
    warn_k_large: float = P(
        1000.0, "-", "ours",
        "warn above this K: b/L < 0.046 (b/L ~ sqrt(2/K) to 3%), the rope hangs nearly vertically",
        gt=0,
    )
    length_min_m: float = P(
        0.01, "m", "ours", "calibrate refuses ropes shorter than this (a cantilever test needs a few cm)",
        gt=0,
    )
    length_max_m: float = P(
        100.0, "m", "ours", "calibrate refuses ropes longer than this (a bench test; 1e300 m is a typo)", gt=0,
    )
    mass_min_kg: float = P(1e-5, "kg", "ours", "calibrate refuses rope masses below this (10 mg)", gt=0)
    mass_max_kg: float = P(1000.0, "kg", "ours", "calibrate refuses rope masses above this", gt=0)
    lambda_min_kg_per_m: float = P(
        1e-5, "kg/m", "ours",
        "linear density bounds of a DLO: sewing thread ~1e-4 kg/m, heavy cable ~10 kg/m", gt=0,
    )
    lambda_max_kg_per_m: float = P(
        100.0, "kg/m", "ours", "upper linear density bound of calibrate and predict", gt=0,
    )


@dataclass(frozen=True)
class AnalysisParams:
    """Statistical models of the study analysis."""

    ci_level: float = P(0.95, "-", "ours", "confidence level of plotted intervals", gt=0, lt=1)
    separation_abs_coef: float = P(
        10.0, "-", "ours", "a GEE logit coefficient beyond this flags (quasi-)separation",
        gt=0,
    )
    gee_ddof_scale: int = P(
        0, "-", "ours",
        "degrees of freedom removed when GEE estimates the scale and the exchangeable "
        "correlation; 0 is geepack's moment estimator (statsmodels' default is the "
        "number of coefficients), so our GEE matches the R reference",
        ge=0,
    )
    star_1: float = P(0.05, "-", "paper", "p below this earns one star (*)", gt=0, lt=1)
    star_2: float = P(0.01, "-", "paper", "p below this earns two stars (**)", gt=0, lt=1)
    star_3: float = P(0.001, "-", "paper", "p below this earns three stars (***)", gt=0, lt=1)
    gee_stars_cov: str = P(
        "bias_reduced", "-", "ours",
        "GEE covariance behind the stars: with 22 clusters the robust sandwich is "
        "anti-conservative, the Mancl-DeRouen bias-reduced one less so",
        choices=("bias_reduced", "robust"),
    )
    lmm_optimizers: tuple[str, ...] = P(
        ("bfgs", "cg"), "-", "ours",
        "MixedLM is fitted with each optimizer and the highest REML llf kept: one "
        "optimizer can stop short without failing (NOTES.md); lbfgs often hits a "
        "singular matrix here, bfgs and cg are the fastest that reach the optimum",
    )
    lmm_fallback_optimizers: tuple[str, ...] = P(
        ("powell", "nm"), "-", "ours",
        "also tried when no optimizer above converged or their REML llfs disagree",
    )
    lmm_llf_tol: float = P(
        1e-4, "-", "ours", "REML llfs closer than this count as the same optimum",
        gt=0,
    )
    firth_max_iter: int = P(100, "-", "ours", "Newton iterations of the Firth logistic fit", ge=1)
    firth_tol: float = P(1e-10, "-", "ours", "Firth fit stops when the max |step| is below this", gt=0)
    reconstruction_seed: int = P(
        20240, "-", "ours", "seed of the latent model behind the bundled study reconstruction",
        ge=0,
    )
    small_sample: bool = P(
        True, "-", "ours",
        "stars and CIs use t / F reference distributions on (clusters - 1) df with the "
        "bias-reduced GEE covariance (LMM: REML covariance); the asymptotic z / chi-square "
        "p-values are reported beside them",
    )
    min_clusters_for_stars: int = P(
        6, "-", "ours",
        "a contrast family fitted on fewer participants than this gets no stars, only a note",
        ge=2,
    )
    bootstrap_reps: int = P(
        2000, "-", "ours", "cluster (participant) bootstrap resamples behind the figures' intervals",
        ge=100,
    )
    bootstrap_seed: int = P(0, "-", "ours", "seed of the cluster bootstrap", ge=0)
