"""The terminal summary of a characterisation: what ``gyrolab characterize`` and ``gyrolab fit`` print.

Plain text from the typed results (:class:`~gyrolab.characterize.Characterization`,
:class:`gyrolab.allan.NoiseFit`), never from their JSON: a table of N, B and K per axis
with the spike counts, one line per fitted model, the Kalibr values and the notes.
"""

from __future__ import annotations

__all__ = ["COLUMNS", "model_line", "summary_table"]


#: The terms the table has a column for; the model line names every other component of the fit.
COLUMNS = ("N", "B", "K")


def model_line(name, fit, kind):
    """One line on the model the GMM fit selected.

    Parameters
    ----------
    name : str
        What the line is about (an axis, a curve file).
    fit : gyrolab.allan.NoiseFit
        The fit (method "gmm": ``fit.model`` is set).
    kind : gyrolab.characterize.SensorKind
        The sensor, for the components' labels and units.

    Returns
    -------
    str
        The model's name, J test p value, inflation, the fitted range's first tau [s], and each
        component beyond the table's columns (Q, R, Gauss-Markov terms, the low-pass, lines) with
        its values.
    """
    others = "".join(f"; {label}" for comp, label in kind.component_labels(fit).values()
                     if comp.kind not in COLUMNS and comp.coefficient > 0)
    return (f"{name}: model {fit.model}, J test p = {fit.p_value:.2g}, inflation {fit.inflation:.3g}, "
            f"fit from tau {fit.tau_min:.3g} s{others}")


def summary_table(char, said=str):
    """The terminal summary of a characterisation, from the typed result (not from its JSON).

    Parameters
    ----------
    char : gyrolab.characterize.Characterization
    said : callable, optional
        Turns a note into the caller's words (the command line names parameters as its flags,
        :meth:`gyrolab.errors.NamesParameters.named`); default ``str``.

    Returns
    -------
    str
        The log's line, per sensor a table of N, B (with the Allan minimum / 0.664), K and the
        spike count per axis, the model lines, the Kalibr values and the notes.
    """
    s = char.log.timing
    lines = [
        f"{char.log.name}: {char.log.format}, {char.samples} samples at {1.0 / char.dt:.6g} Hz "
        f"({char.samples * char.dt:.6g} s), gaps {s.n_gaps}, jitter {s.jitter_std:.3g} s",
    ]

    def fmt(a, symbol):
        term = a.term(symbol)
        if term is None:
            return "not fitted"
        value, unc, _ = term
        limit = a.term_upper_limit(symbol)
        if value is None:
            return "undefined"
        if limit is not None and not value > 0:
            return f"< {limit:.4g}"  # one-sided 95 % upper limit of a term not seen
        if unc is None:
            return f"{value:.4g}" + (" (none seen)" if value == 0 else "")
        return f"{value:.4g} +- {unc:.2g}"

    for kind in char.sensors:
        axes = char.sensor_axes(kind)
        dead = [f"{kind.axis_prefix + d.axis:<6}dead: constant {d.value:g} {kind.rate_unit}, not analysed"
                for (key, _), d in char.dead.items() if key == kind.key]
        if not axes:
            lines += dead
            continue
        blank = [""] if len(lines) > 1 else []  # a blank line between the sensors' tables
        unit = {sym: kind.term_unit(sym) for sym in COLUMNS}
        head = (f"{'axis':<6}{kind.labels['N'] + ' [' + unit['N'] + ']':>24}"
                f"{kind.labels['B'] + ' [' + unit['B'] + ']':>24}{'min/0.664 [' + unit['B'] + ']':>19}"
                f"{kind.labels['K'] + ' [' + unit['K'] + ']':>24}{'spikes':>8}")
        lines += blank + [head, "-" * len(head)]
        for a in axes:
            bmin = kind.in_system("B", a.minimum.bias_instability)[0]
            spikes = char.outliers[(kind.key, a.axis)].count
            lines.append(f"{kind.axis_prefix + a.axis:<6}{fmt(a, 'N'):>24}{fmt(a, 'B'):>24}"
                         f"{bmin:>19.4g}{fmt(a, 'K'):>24}{spikes:>8}")
        lines += dead
        lines += [model_line(kind.axis_prefix + a.axis, a.fit, kind) for a in axes if a.fit.model is not None]
        if any(a.term_upper_limit(s) is not None for a in axes for s in COLUMNS):
            lines.append("< X: not seen in this log; X is the one-sided 95 % upper limit")
    k = char.kalibr
    lines += ["", f"kalibr: gyroscope_noise_density {k['gyroscope_noise_density']:.4g} rad/s/sqrt(Hz), "
                  f"gyroscope_random_walk {k['gyroscope_random_walk']:.4g} rad/s^2/sqrt(Hz)"]
    if "accelerometer_noise_density" in k:
        lines.append(f"        accelerometer_noise_density {k['accelerometer_noise_density']:.4g} m/s^2/sqrt(Hz), "
                     f"accelerometer_random_walk {k['accelerometer_random_walk']:.4g} m/s^3/sqrt(Hz)")
    return "\n".join(lines + [f"note: {said(note)}" for note in char.notes])
