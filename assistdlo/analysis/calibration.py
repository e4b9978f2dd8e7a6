"""Rope calibration: cantilever measurement -> K -> flexural rigidity EI, and back.

A rope of total length L and mass m (lambda = m / L) is clamped with a free
length L_free; its tip lies b_proj ahead of the clamp. The heavy elastica
(:mod:`assistdlo.analysis.elastica`) maps K = lambda g L_free^3 / EI to the
ratio b_proj / L_free; :func:`k_from_ratio` inverts it (monotone PCHIP lookup,
then Newton steps against the exact BVP) and :func:`calibrate` returns EI with
an interval for given measurement tolerances. :func:`predict` goes the other
way (EI -> projection and shape).

>>> from assistdlo.analysis.calibration import calibrate, predict
>>> p = predict(EI_Nm2=0.0235, lambda_kg_per_m=0.0358, free_length_m=0.9)
>>> c = calibrate(3.91, 0.14, 0.9, p.projection_m)
>>> round(c.EI_Nm2, 5)
0.0235
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import asdict, dataclass, field

import numpy as np

from assistdlo.analysis.elastica_table import ElasticaTable, elastica_table
from assistdlo.analysis.params import ElasticaParams
from assistdlo.errors import InputError, SolverError

__all__ = [
    "Calibration",
    "ElasticaRangeWarning",
    "Prediction",
    "calibrate",
    "check_physical",
    "ei_from_k",
    "free_length_for_ratio",
    "k_from_ratio",
    "predict",
    "ratio_from_k",
]


class ElasticaRangeWarning(UserWarning):
    """A measurement is near an end of the elastica table, where EI is poorly determined."""


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise InputError(f"{name} must be a positive finite number, got {value!r}: a rope has positive size and mass")
    return v


def _table(params: ElasticaParams | None, table: ElasticaTable | None) -> tuple[ElasticaParams, ElasticaTable]:
    params = params or ElasticaParams()
    return params, (table if table is not None else elastica_table(params))


def ei_from_k(K: float, lambda_kg_per_m: float, free_length_m: float, g: float) -> float:
    """EI = lambda g L_free^3 / K (N m^2)."""
    return lambda_kg_per_m * g * free_length_m**3 / K


def _check_ratio(ratio: float, table: ElasticaTable) -> float:
    r = float(ratio)
    lo, hi = float(table.b_over_L[-1]), float(table.b_over_L[0])
    if not math.isfinite(r):
        raise InputError(f"b_proj / L_free must be finite, got {ratio!r}")
    if r < 0:
        raise InputError(
            f"b_proj / L_free = {r:.6g} is negative: gravity cannot pull the tip behind the clamp; "
            "measure the projection from the clamp edge towards the tip"
        )
    if r >= 1:
        raise InputError(
            f"b_proj / L_free = {r:.6g} >= 1: an inextensible rope cannot project further than its "
            "free length (1 would mean infinite rigidity); check both lengths"
        )
    if r <= lo:
        raise InputError(
            f"b_proj / L_free = {r:.6g} is at or below the table's lowest value {lo:.6g} "
            f"(K = {table.K[-1]:.3g}): the rope hangs almost vertically and EI is not resolvable; "
            "use a shorter free length"
        )
    if r >= hi:
        raise InputError(
            f"b_proj / L_free = {r:.6g} is at or above the table's highest value {hi:.12g} "
            f"(K = {table.K[0]:.3g}): the rope is too straight for its sag to be measured; "
            "use a longer free length"
        )
    return r


def _warn_range(K: float, ratio: float, params: ElasticaParams) -> str | None:
    """A warning text when K is in an asymptotic regime, else None."""
    msg = None
    if K < params.warn_k_small:
        msg = (
            f"K = {K:.3g} < {params.warn_k_small:g}: small-deflection regime, b/L = 1 - K^2/112 "
            f"(1 - b/L = {1 - ratio:.3g}), so EI ~ 1/sqrt(1 - b/L) and a tiny error in b_proj "
            "moves EI a lot; use a longer free length"
        )
    elif K > params.warn_k_large:
        msg = (
            f"K = {K:.3g} > {params.warn_k_large:g}: large-deflection regime, b/L ~ sqrt(2/K) "
            f"(b/L = {ratio:.3g}), the rope hangs nearly vertically; use a shorter free length"
        )
    if msg is not None:
        warnings.warn(msg, ElasticaRangeWarning, stacklevel=3)
    return msg


def ratio_from_k(
    K: float, params: ElasticaParams | None = None, table: ElasticaTable | None = None, *, exact: bool = True
) -> float:
    """b_proj / L_free at K: the exact BVP (``exact``) or the table's PCHIP interpolation."""
    params, table = _table(params, table)
    if not exact:
        if not table.K[0] <= K <= table.K[-1]:
            raise InputError(f"K = {K!r} is outside the table's range [{table.K[0]:g}, {table.K[-1]:g}]")
        log_k = np.log(K)
        if np.exp(table.log_b_of_log_k(log_k)) < 0.5:
            return float(np.exp(table.log_b_of_log_k(log_k)))
        return float(-np.expm1(table.log_q_of_log_k(log_k)))
    return table.solve(K, params).b_over_L


def k_from_ratio(
    ratio: float,
    params: ElasticaParams | None = None,
    table: ElasticaTable | None = None,
    *,
    refine: bool = True,
) -> float:
    """K for a measured b_proj / L_free.

    PCHIP interpolation of log K against log(1 - b/L) (or log(b/L) below 1/2,
    whichever varies faster), both monotone; with ``refine``, Newton steps on
    log K against the exact BVP, using the table's slope, until the step is
    below ``params.inverse_rtol``.

    Raises
    ------
    InputError
        The ratio is negative, >= 1 or outside the table (message says why).
    """
    params, table = _table(params, table)
    r = _check_ratio(ratio, table)
    use_b = r < 0.5
    target = math.log(r) if use_b else math.log1p(-r)
    log_k = float(table.log_k_of_log_b(target) if use_b else table.log_k_of_log_q(target))
    if not refine:
        return math.exp(log_k)
    lo, hi = math.log(table.K[0]), math.log(table.K[-1])
    slope_fn = table.log_q_of_log_k.derivative()
    for _ in range(params.inverse_max_iter):
        sol = table.solve(math.exp(log_k), params)
        dq = float(slope_fn(log_k))  # d log q / d log K
        if use_b:
            f = math.log(sol.b_over_L) - target
            slope = -dq * sol.one_minus_b / sol.b_over_L  # d log b / d log K
        else:
            f = math.log(sol.one_minus_b) - target
            slope = dq
        step = -f / slope
        log_k = min(max(log_k + step, lo), hi)
        if abs(step) < params.inverse_rtol:
            return math.exp(log_k)
    raise SolverError(f"heavy elastica: inverse did not converge for b/L = {r!r} (last K = {math.exp(log_k):.6g})")


def _dlogk_dlogr(K: float, table: ElasticaTable) -> float:
    """d log K / d log(b/L) from the table's slope (negative)."""
    dq = float(table.log_q_of_log_k.derivative()(math.log(K)))
    q = float(np.exp(table.log_q_of_log_k(math.log(K))))
    return -(1.0 - q) / (q * dq)


@dataclass(frozen=True)
class Calibration:
    """EI from one cantilever measurement.

    ``EI_interval_Nm2`` takes every corner of the tolerance box (EI is monotone
    in each input: + in mass, - in length, either sign in L_free and b_proj), so
    it bounds EI whenever the box does not straddle the sign change of
    d EI / d L_free; ``inf`` / ``0`` mark a corner outside the table.
    ``EI_linear_Nm2`` is the first-order worst case EI +- sum |dEI/dx| dx.
    """

    length_m: float
    mass_kg: float
    free_length_m: float
    projection_m: float
    lambda_kg_per_m: float
    ratio: float
    K: float
    EI_Nm2: float
    EI_interval_Nm2: tuple[float, float]
    EI_linear_Nm2: tuple[float, float]
    tolerances: dict[str, float]
    warnings: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict:
        """Plain dict for JSON (``inf`` as ``None``)."""
        d = asdict(self)
        for key in ("EI_interval_Nm2", "EI_linear_Nm2"):
            d[key] = [v if math.isfinite(v) else None for v in d[key]]
        d["warnings"] = list(self.warnings)
        return d


def _check_lengths(length_m: float, mass_kg: float, free_length_m: float, projection_m: float) -> None:
    _positive("length", length_m)
    _positive("mass", mass_kg)
    _positive("free length", free_length_m)
    if projection_m < 0:
        raise InputError(
            f"projection b_proj = {projection_m!r} m is negative: gravity cannot pull the tip behind the clamp"
        )
    if projection_m > free_length_m:
        raise InputError(
            f"projection b_proj = {projection_m!r} m exceeds the free length {free_length_m!r} m: "
            "the tip of an inextensible rope cannot lie further out than the rope is long"
        )
    if free_length_m > length_m:
        raise InputError(
            f"free length {free_length_m!r} m exceeds the rope length {length_m!r} m: "
            "the clamp cannot free more rope than there is"
        )


def _in_range(name: str, value: float, lo: float, hi: float, unit: str, fields: str) -> None:
    """A measured quantity inside its physical range (bounds: ``elastica.<fields>``)."""
    if not lo < hi:
        raise InputError(f"elastica.{fields.replace('/', ' < elastica.')} must hold, got "
                         f"{lo!r} >= {hi!r}")
    if not lo <= value <= hi:
        raise InputError(f"{name} = {value:.6g} {unit} is outside the physical range [{lo:g}, {hi:g}] "
                         f"{unit} of a rope (elastica.{fields}); check the units")


def check_physical(params: ElasticaParams, *, length_m: float | None = None,
                   mass_kg: float | None = None, lambda_kg_per_m: float | None = None) -> None:
    """Refuse quantities no rope has (``--length 1e300``), with the bounds as parameters.

    Raises
    ------
    InputError
        Naming the quantity, its value and the ``elastica.*`` bounds.
    """
    if length_m is not None:
        _in_range("length", length_m, params.length_min_m, params.length_max_m, "m",
                  "length_min_m/length_max_m")
    if mass_kg is not None:
        _in_range("mass", mass_kg, params.mass_min_kg, params.mass_max_kg, "kg",
                  "mass_min_kg/mass_max_kg")
    if lambda_kg_per_m is None and length_m is not None and mass_kg is not None:
        lambda_kg_per_m = mass_kg / length_m
    if lambda_kg_per_m is not None:
        _in_range("linear density lambda", lambda_kg_per_m, params.lambda_min_kg_per_m,
                  params.lambda_max_kg_per_m, "kg/m", "lambda_min_kg_per_m/lambda_max_kg_per_m")


def _clip_interval(lo: float, hi: float) -> tuple[float, float]:
    """EI bounds clipped at 0 (a rigidity is never negative); an unbounded side stays ``inf``."""
    return max(lo, 0.0), max(hi, 0.0)


def calibrate(
    length_m: float,
    mass_kg: float,
    free_length_m: float,
    projection_m: float,
    *,
    tol_length_m: float = 0.0,
    tol_mass_kg: float = 0.0,
    tol_free_length_m: float | None = None,
    tol_projection_m: float = 0.0,
    params: ElasticaParams | None = None,
    table: ElasticaTable | None = None,
) -> Calibration:
    """EI (N m^2) of a rope from a large-deflection cantilever test.

    Parameters
    ----------
    length_m, mass_kg : float
        Whole rope: lambda = mass / length.
    free_length_m : float
        L_free, rope length minus clamp contact (m).
    projection_m : float
        b_proj, horizontal distance from the clamp to the tip (m).
    tol_length_m, tol_mass_kg, tol_free_length_m, tol_projection_m : float
        +- absolute measurement tolerances (``tol_free_length_m`` defaults to
        ``tol_length_m``).
    """
    params, table = _table(params, table)
    _check_lengths(length_m, mass_kg, free_length_m, projection_m)
    check_physical(params, length_m=length_m, mass_kg=mass_kg)
    tol_free_length_m = tol_length_m if tol_free_length_m is None else tol_free_length_m
    tols = {
        "length_m": float(tol_length_m),
        "mass_kg": float(tol_mass_kg),
        "free_length_m": float(tol_free_length_m),
        "projection_m": float(tol_projection_m),
    }
    for name, t in tols.items():
        if not math.isfinite(t) or t < 0:
            raise InputError(f"tolerance on {name} must be >= 0, got {t!r}")
    lam = mass_kg / length_m
    ratio = projection_m / free_length_m
    K = k_from_ratio(ratio, params, table)
    g = params.g_m_per_s2
    EI = ei_from_k(K, lam, free_length_m, g)
    with warnings.catch_warnings(record=True):
        warned = _warn_range(K, ratio, params)

    # Corners of the tolerance box: 4 distinct ratios, each solved once.
    k_cache: dict[tuple[float, float], float] = {}

    def corner_ei(L: float, m: float, lf: float, b: float) -> float:
        if L <= 0 or m <= 0 or lf <= 0:
            return 0.0
        r = b / lf
        if r >= table.b_over_L[0]:
            return math.inf
        if r <= table.b_over_L[-1]:
            return 0.0
        if (lf, b) not in k_cache:
            k_cache[(lf, b)] = k_from_ratio(max(r, 0.0), params, table)
        return ei_from_k(k_cache[(lf, b)], m / L, lf, g)

    values = [
        corner_ei(length_m + a * tols["length_m"], mass_kg + c * tols["mass_kg"],
                  free_length_m + d * tols["free_length_m"], projection_m + e * tols["projection_m"])
        for a, c, d, e in itertools.product((-1.0, 1.0), repeat=4)
    ]
    interval = _clip_interval(min(values), max(values))
    # First order: d ln EI = d ln m - d ln L + (3 + eta) d ln L_free - eta d ln b, eta = dlnK/dlnr.
    eta = _dlogk_dlogr(K, table)
    rel = (
        tols["mass_kg"] / mass_kg
        + tols["length_m"] / length_m
        + abs(3.0 + eta) * tols["free_length_m"] / free_length_m
        + (abs(eta) * tols["projection_m"] / projection_m if projection_m > 0 else math.inf)
    )
    # a relative error above 1 makes the first-order lower bound negative: clip it at 0
    linear = _clip_interval(EI * (1.0 - rel), EI * (1.0 + rel))
    if warned is not None:
        warnings.warn(warned, ElasticaRangeWarning, stacklevel=2)
    return Calibration(
        length_m=float(length_m),
        mass_kg=float(mass_kg),
        free_length_m=float(free_length_m),
        projection_m=float(projection_m),
        lambda_kg_per_m=lam,
        ratio=ratio,
        K=K,
        EI_Nm2=EI,
        EI_interval_Nm2=interval,
        EI_linear_Nm2=linear,
        tolerances=tols,
        warnings=() if warned is None else (warned,),
    )


@dataclass(frozen=True)
class Prediction:
    """Expected cantilever shape of a rope of known EI.

    Attributes
    ----------
    K, ratio : float
        Loading parameter and b_proj / L_free.
    projection_m, drop_m : float
        Tip ahead of and below the clamp (m).
    tip_angle_rad : float
    x_m, y_m : (n,) arrays
        Centreline, clamp at the origin, y up (m).
    """

    EI_Nm2: float
    lambda_kg_per_m: float
    free_length_m: float
    K: float
    ratio: float
    projection_m: float
    drop_m: float
    tip_angle_rad: float
    x_m: np.ndarray = field(repr=False)
    y_m: np.ndarray = field(repr=False)

    def to_dict(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k not in ("x_m", "y_m")}
        return d


def predict(
    EI_Nm2: float,
    lambda_kg_per_m: float,
    free_length_m: float,
    *,
    n: int = 101,
    params: ElasticaParams | None = None,
    table: ElasticaTable | None = None,
) -> Prediction:
    """Projection and shape of a clamped rope (EI N m^2, lambda kg/m, L_free m)."""
    params, table = _table(params, table)
    _positive("EI", EI_Nm2)
    _positive("lambda", lambda_kg_per_m)
    _positive("free length", free_length_m)
    check_physical(params, lambda_kg_per_m=lambda_kg_per_m)
    _in_range("free length", free_length_m, params.length_min_m, params.length_max_m, "m",
              "length_min_m/length_max_m")
    K = lambda_kg_per_m * params.g_m_per_s2 * free_length_m**3 / EI_Nm2
    if not table.K[0] <= K <= table.K[-1]:
        raise InputError(
            f"K = lambda g L_free^3 / EI = {K:.4g} is outside the table's range "
            f"[{table.K[0]:g}, {table.K[-1]:g}]: free length {free_length_m} m is too "
            f"{'short' if K < table.K[0] else 'long'} for EI = {EI_Nm2} N m^2"
        )
    sol = table.solve(K, params)
    x, y = sol.shape(n)
    return Prediction(
        EI_Nm2=float(EI_Nm2),
        lambda_kg_per_m=float(lambda_kg_per_m),
        free_length_m=float(free_length_m),
        K=K,
        ratio=sol.b_over_L,
        projection_m=free_length_m * sol.b_over_L,
        drop_m=free_length_m * sol.drop,
        tip_angle_rad=sol.tip_angle_rad,
        x_m=free_length_m * x,
        y_m=free_length_m * y,
    )


def free_length_for_ratio(
    ratio: float,
    EI_Nm2: float,
    lambda_kg_per_m: float,
    params: ElasticaParams | None = None,
    table: ElasticaTable | None = None,
) -> float:
    """The free length (m) at which the rope shows b_proj / L_free = ``ratio``."""
    params, table = _table(params, table)
    K = k_from_ratio(ratio, params, table)
    return (K * _positive("EI", EI_Nm2) / (_positive("lambda", lambda_kg_per_m) * params.g_m_per_s2)) ** (1 / 3)
