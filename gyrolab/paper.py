"""The paper's pipeline, step by step, as the figure notebooks use it.

Small functions that several notebooks need: read a log by its
project-relative path (as a :class:`gyrolab.io.ImuLog`), choose the filter's
Q and R from identified noise terms (the paper gives neither), run the
rate-table comparison (raw, eq. 5 compensation, Kalman filter, RTS smoother),
and turn results into the tables that the values files carry into the report.
Eq. 4 wants the acceleration in g: :meth:`gyrolab.io.ImuLog.accel_g` gives it
(the log holds m/s^2; the one factor between them is
:data:`gyrolab.units.STANDARD_GRAVITY`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import allan, model, tuning
from ._lazy import lazy_import
from ._validate import choice
from .errors import InputError
from .io import read_imu_log
from .paths import resolve
from .units import UNITS, convert_term

# Loaded when first used (gyrolab._lazy): Fig. 1's notebook needs none of them.
kalman = lazy_import("gyrolab.kalman")  # numba: only the filtering functions need it
evaluate = lazy_import("gyrolab.evaluate")  # tracking errors (imports kalman)

__all__ = [
    "load_log",
    "identify_noise",
    "filter_tuning",
    "tuning_from_fit",
    "rate_table_run",
    "noise_table",
    "error_table",
    "tradeoff_table",
    "readoff_values",
    "duration_text",
]


def load_log(path, **options):
    """Read a log given relative to the project folder (or absolute).

    :func:`gyrolab.io.read_imu_log` on :func:`gyrolab.paths.resolve` of `path`,
    so that a notebook's parameters name logs the same way wherever it runs.

    Parameters
    ----------
    path : str or Path
        E.g. ``"data/raw/static_short.csv"``: the project's raw logs, or a log
        in any format :func:`gyrolab.io.read_imu_log` reads.
    **options
        Keyword arguments of :func:`gyrolab.io.read_imu_log` (units,
        sensitivity, sample_rate, ...) for logs in other formats.

    Returns
    -------
    gyrolab.io.ImuLog
        ``rate(axis)`` [deg/s], ``time`` [s], ``dt`` [s]; for a raw log also
        ``temperature`` [degC], ``accel_g(axis)`` [g], ``reference`` [deg/s]
        (rate-table runs) and ``meta``.
    """
    return read_imu_log(resolve(path), **options)


def identify_noise(rate, dt, *, terms=("N", "B", "K", "GM"), per_decade=10):
    """Overlapping Allan deviation on a log grid and the noise-term fit (eqs. 13-14), efficient GMM.

    The fit is :func:`gyrolab.allan.fit_noise_terms`'s default, method "gmm"
    (model selection among roll-off and Gauss-Markov structures, calibrated
    uncertainties), the same as ``gyrolab characterize``.

    Parameters
    ----------
    rate : array_like, shape (n,)
        Static rate record. [deg/s]
    dt : float
        Sample period. [s]
    terms : tuple of str
        Noise terms to fit (IEEE Std 952 symbols, and "GM" for the
        Gauss-Markov candidates of method "gmm").
    per_decade : int
        Density of the tau grid. [points per decade]

    Returns
    -------
    result : gyrolab.allan.AllanResult
    fit : gyrolab.allan.NoiseFit
    """
    result = allan.allan_deviation(rate, dt, taus="log", per_decade=per_decade)
    return result, allan.fit_noise_terms(result, method="gmm", terms=terms)


def filter_tuning(noise_log, axis="x", *, q=None, r=None, log_options=None):
    """Q and R for the paper's filter, from the noise terms of a static log.

    Reads `noise_log`, identifies its noise (:func:`identify_noise`) and derives
    the tuning from it (:func:`tuning_from_fit`).

    Parameters
    ----------
    noise_log : str or Path
        A long static log (project-relative or absolute).
    axis : {"x", "y", "z"}
        Gyro axis.
    q, r : float, optional
        Overrides. [(deg/s)^2]
    log_options : dict, optional
        How to read a log in another format (:func:`load_log`).

    Returns
    -------
    gyrolab.tuning.Tuning
        With ``log`` and ``axis`` set.
    """
    raw = load_log(noise_log, **(log_options or {}))
    result, fit = identify_noise(raw.rate(axis), raw.dt)
    return tuning_from_fit(result, fit, q=q, r=r, log=noise_log, axis=axis)


def tuning_from_fit(result, fit, *, q=None, r=None, log=None, axis=None):
    """Q and R for the paper's filter from an identified Allan curve and its noise fit.

    The paper states neither. R = N^2/dt and Q = K^2 dt plus a Gauss-Markov
    stand-in for the bias instability (:func:`gyrolab.tuning.qr_from_fit`),
    from the fit's N, B and K; a value passed as `q` or `r` overrides its
    derived counterpart. The source sentence adds the log, the terms in
    datasheet units and the overrides.

    Parameters
    ----------
    result : gyrolab.allan.AllanResult
        The static log's Allan deviation (gives dt).
    fit : gyrolab.allan.NoiseFit
        The noise-term fit made on `result`.
    q, r : float, optional
        Overrides. [(deg/s)^2]
    log : str or Path, optional
        The static log, as the source sentence names it (default: "the static log").
    axis : str, optional
        Its gyro axis.

    Returns
    -------
    gyrolab.tuning.Tuning
    """
    derived = tuning.qr_from_fit(fit, result)
    quoted = ", ".join(_quoted_term(fit, s, name)
                       for s, name in (("N", "angle_random_walk"), ("B", "bias_instability"), ("K", "rate_random_walk")))
    named = "the static log" if log is None else log
    source = f"{derived.source}, from the noise terms of {named} ({quoted}, dt = {result.dt:g} s)"
    if q is not None or r is not None:
        source += "; overridden: " + ", ".join(
            f"{name} = {value:g}" for name, value in (("Q", q), ("R", r)) if value is not None
        )
    return dataclasses.replace(
        derived, q=float(derived.q if q is None else q), r=float(derived.r if r is None else r), source=source,
        log=None if log is None else str(log), axis=axis,
    )


def _quoted_term(fit, symbol, name):
    """A fitted term for a sentence, in datasheet units: ``B = 19.4 deg/h``; one not seen as
    ``characterize`` prints it, ``B < 4.0 deg/h`` (its one-sided 95 % upper limit); never ``B = 0``."""
    value = getattr(fit, name)
    term = fit.terms.get(symbol)
    if not value and term is not None and term.upper_limit is not None:
        limit, unit = term.upper_limit_in("datasheet")
        return f"{symbol} < {limit:.3g} {unit} (not seen: one-sided 95 % upper limit)"
    if not value:
        return f"{symbol} not fitted"
    return "{} = {:.3g} {}".format(symbol, *convert_term(symbol, value))


def _phases(reference):
    """Split a rate-table run into its ramp and constant-rate phases (index slices)."""
    ref = np.asarray(reference, dtype=float)
    top = ref.max()
    reached = int(np.flatnonzero(ref >= top - 1e-9 * max(abs(top), 1.0))[0])
    return {"ramp": slice(0, reached), "constant": slice(reached, ref.size)}


def rate_table_run(log, static_log, *, q_static, r, phase, axis="x", q_table):
    """The paper's rate-table comparison (Figs 4-5) on one phase of the run.

    The paper records the ramp and the constant-rate phase as two records of
    1000 samples each; each is compensated and filtered on its own here, the
    filter starting from the phase's first sample.

    Parameters
    ----------
    log : str or Path
        Rate-table raw log with its commanded-rate reference.
    static_log : str or Path
        Static log whose constant zero-offset J (eq. 6) is the bias A0 of eq. 5.
    q_static, r : float
        Q and R from the static noise terms (a :class:`gyrolab.tuning.Tuning`'s
        ``q`` and ``r``, which the report's tuning node derives once). [(deg/s)^2]
    phase : {"ramp", "constant"}
        Which phase: the uniform acceleration, or the constant rate.
    axis : {"x", "y", "z"}
        The axis along the table's rotation axis.
    q_table : float
        Q for a moving table. [(deg/s)^2]

    Returns
    -------
    dict
        ``time`` [s], ``dt`` [s], ``reference`` [deg/s], ``bias`` J [deg/s],
        ``r``, ``q_static``, ``q_table`` [(deg/s)^2], ``series`` (name -> rate
        [deg/s]: raw, eq. 5 compensation, the filter with each Q, the RTS
        smoother), ``errors`` (name -> :class:`gyrolab.evaluate.TrackingError`,
        the filters' lag measured against their input) and ``lowpass`` (name ->
        the settled filter's :func:`gyrolab.kalman.equivalent_lowpass`, whose
        ``ramp_lag`` is the closed-form lag to compare with the measured one).
    """
    choice(phase, ("ramp", "constant"), "phase")
    raw = load_log(log)
    if raw.reference is None or raw.temperature is None:
        raise InputError(
            "no commanded-rate reference" if raw.reference is None else "no die temperature",
            "a rate-table run is a raw log with its temperature column and its <stem>.reference.csv "
            "(eq. 5 needs the temperature, the comparison the commanded rate)",
            file=raw.path,
        )
    sel = _phases(raw.reference)[phase]
    bias = model.split_zero_offset(load_log(static_log).rate(axis)).constant
    r, q_static, q_table = float(r), float(q_static), float(q_table)
    measured = raw.rate(axis)[sel]
    compensated = model.compensate(measured, bias, raw.temperature[sel], raw.accel_g(axis)[sel])
    reference = raw.reference[sel]
    smoothed = kalman.rts_smoother(compensated, q_table, r)  # its forward pass is the table-Q filter
    series = {"raw": measured, "compensated (eq. 5)": compensated}
    errors = {name: evaluate.tracking_error(v, reference, raw.dt) for name, v in series.items()}
    filtered = {
        "+ Kalman, static Q": kalman.kalman_filter(compensated, q_static, r).estimate,
        "+ Kalman, table Q": smoothed.filtered.estimate,
        "+ RTS smoother, table Q": smoothed.estimate,
    }
    for name, values in filtered.items():
        series[name] = values
        errors[name] = evaluate.tracking_error(values, reference, raw.dt, filter_input=compensated)
    return {
        "time": raw.time[sel],
        "dt": raw.dt,
        "reference": reference,
        "bias": bias,
        "r": r,
        "q_static": q_static,
        "q_table": q_table,
        "series": series,
        "errors": errors,
        "lowpass": {
            "static Q": kalman.equivalent_lowpass(q_static, r, raw.dt),
            "table Q": kalman.equivalent_lowpass(q_table, r, raw.dt),
        },
    }


def noise_table(fits):
    """The noise terms of several fits side by side, in datasheet units.

    Parameters
    ----------
    fits : dict
        Label -> :class:`gyrolab.allan.NoiseFit`; all fitted with the same terms.

    Returns
    -------
    dict
        ``{"columns": [...], "rows": [[...], ...], "note": str}`` for a values file;
        a term left undefined by a negative coefficient shows as None; a fit with a
        term it did not see has a column of its own for the one-sided 95 % upper
        limits, and the term's value reads "not seen".
    """
    labels = list(fits)
    symbols = [s for s in UNITS if any(s in f.terms for f in fits.values())]

    def unseen(term):  # not seen (method "gmm"): quoted by its one-sided 95 % upper limit
        return term is not None and term.upper_limit is not None and not term.value

    limited = {label: any(unseen(t) for t in fits[label].terms.values()) for label in labels}
    columns = ["term", "unit"]
    for label in labels:
        columns += [label, "1σ"] + (["95 % upper limit"] if limited[label] else [])
    rows = []
    for symbol in symbols:
        first = next(f.terms[symbol] for f in fits.values() if symbol in f.terms)
        row = [f"{first.name} ({symbol})", first.in_units("datasheet")[2]]
        for label in labels:
            term = fits[label].terms.get(symbol)
            value, sigma, _ = term.in_units("datasheet") if term is not None else (None, None, None)
            limit = None
            if unseen(term):
                value, sigma, limit = "not seen", None, term.upper_limit_in("datasheet")[0]
            row += [value, sigma] + ([limit] if limited[label] else [])
        rows.append(row)
    methods = {f.method for f in fits.values()}
    notes = ["A dash: the term is undefined because ordinary least squares gave its coefficient A_n < 0, "
             "or it was not fitted, or (1σ column) the non-negative fit put it at its bound 0."]
    if methods & {"ols", "nnls"}:
        notes.append("OLS and NNLS uncertainties are 1σ from the fit's covariance and optimistic, since "
                     "neighbouring Allan points are correlated.")
    if "gmm" in methods:
        notes.append("GMM uncertainties are 1σ from the Allan variances' full covariance, with the model "
                     "selection's uncertainty; their coverage is measured by `make validate` (docs/estimator.md).")
    return {"columns": columns, "rows": rows, "note": " ".join(notes)}


def error_table(errors):
    """Tracking errors (:class:`gyrolab.evaluate.TrackingError` by name) as a table."""
    columns = ["series", "RMSE [deg/s]", "max |error| [deg/s]", "mean error [deg/s]", "std [deg/s]", "lag [s]"]
    rows = [[name, e.rmse, e.max_abs, e.mean, e.std, e.lag] for name, e in errors.items()]
    return {"columns": columns, "rows": rows}


def tradeoff_table(rows):
    """Rows of :func:`gyrolab.evaluate.q_tradeoff` as a table."""
    columns = ["Q [(deg/s)^2]", "steady gain", "RMSE [deg/s]", "std [deg/s]", "lag [s]", "max |error| [deg/s]"]
    return {
        "columns": columns,
        "rows": [[r["q"], r["gain"], r["rmse"], r["std"], r["lag"], r["max_abs"]] for r in rows],
    }


def readoff_values(readoff):
    """The classic slope read-offs (:func:`gyrolab.allan.read_off_terms`) as quoted values, datasheet units."""
    out = {}
    for symbol, item in readoff.items():
        if item.value is None:
            out[f"slope read-off {symbol}"] = f"none ({item.reason})"
        else:
            value, unit = convert_term(symbol, item.value, "datasheet")
            out[f"slope read-off {symbol} [{unit}]"] = value
    return out


def duration_text(seconds):
    """A record's length for labels: '100 s', '7.5 min', '3 h'."""
    if seconds < 120:
        return f"{seconds:.3g} s"
    if seconds < 7200:
        return f"{seconds / 60:.3g} min"
    return f"{seconds / 3600:.3g} h"
