"""gyrolab.explore: the cache really avoids recomputation, the views hold the package's numbers,
the redraw updates the expected artists in place, and notebooks/explore.ipynb runs headless.

The logs are simulated here (seeded) and written in the project's raw-log format into a temporary
folder, so these tests do not depend on data/raw; only the notebook test reads the committed logs.
Caching is checked by counting computations (Explorer.counts), never by timing.
"""

from __future__ import annotations

import html
import math

import importlib.util

import numpy as np
import pandas as pd
import pytest

from gyrolab import GyrolabError, allan, kalman, model, paths, tuning
from gyrolab.evaluate import tracking_error
from gyrolab.explore import Explorer, Panels, envelope, fast_log_ticks
from gyrolab.io.rawlog import make_meta, read_raw_log, write_raw_log
from gyrolab.simulate import GyroNoise, simulate_log

DT = 0.1
NOISE = GyroNoise.from_datasheet(angle_random_walk=0.6, bias_instability=20.0, rate_random_walk=50.0)
BIAS = [-3.34, 1.09, -0.5]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _write_static(folder, name, n, seed):
    sim = simulate_log(np.zeros((n, 3)), DT, bias=BIAS, temperature=np.full(n, 25.0),
                       acceleration=[0.0, 0.0, 1.0], noise=NOISE, rng=seed)
    meta = make_meta(DT, description=name, provenance={"generator": "tests/test_explore.py", "seed": seed})
    write_raw_log(folder / name, sim.frame, meta, read_only=False)
    return folder / f"{name}.csv"


def _write_table(folder, name, seed):
    n = 1000
    t = np.arange(n) * DT
    command = np.minimum(0.6 * t, 30.0)  # 0.6 deg/s^2 ramp for 50 s, then constant
    rate = np.zeros((n, 3))
    rate[:, 0] = command
    temperature = 25.0 + 1.5 * (1.0 - np.exp(-t / 120.0))
    sim = simulate_log(rate, DT, bias=BIAS, temperature=temperature, acceleration=[1.0, 0.0, 0.0],
                       noise=NOISE, rng=seed)
    meta = make_meta(DT, description=name, provenance={"generator": "tests/test_explore.py", "seed": seed},
                     reference=True)
    reference = pd.DataFrame({"t_us": sim.frame["t_us"], "commanded_rate_dps": command})
    write_raw_log(folder / name, sim.frame, meta, reference, read_only=False)
    return folder / f"{name}.csv"


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("explore_logs")
    return {
        "static_short": _write_static(folder, "static_short", 1000, 11),
        "static_long": _write_static(folder, "static_long", 6000, 12),
        "ratetable": _write_table(folder, "ratetable", 13),
    }


@pytest.fixture
def explorer(logs):
    return Explorer(logs, log="static_long", q=1e-6, r=1e-3)


def _delta(ex, before):
    return {k: v - before.get(k, 0) for k, v in ex.counts.items() if v != before.get(k, 0)}


# ------------------------------------------------------------------ caching


def test_first_view_computes_each_stage_once(explorer):
    explorer.view()
    # load: the long log, then the static log (for the table's J) and the table log
    assert explorer.counts == {"load": 3, "prepare": 3, "allan": 1, "fit": 1, "filter": 1,
                               "allan_filtered": 1, "table": 1}
    before = dict(explorer.counts)
    explorer.view()
    assert _delta(explorer, before) == {}


def test_q_or_r_change_reruns_only_the_filter_stages(explorer):
    explorer.view()
    before = dict(explorer.counts)
    explorer.update(q=3e-6)
    assert _delta(explorer, before) == {"filter": 1, "allan_filtered": 1, "table": 1}
    before = dict(explorer.counts)
    explorer.update(r=2e-3)
    assert _delta(explorer, before) == {"filter": 1, "allan_filtered": 1, "table": 1}
    before = dict(explorer.counts)
    explorer.update(q=1e-6, r=1e-3)  # back to the first pair: all cached
    assert _delta(explorer, before) == {}


def test_fit_method_change_only_refits(explorer):
    explorer.view()
    before = dict(explorer.counts)
    explorer.update(fit_method="ols")
    assert _delta(explorer, before) == {"fit": 1}
    before = dict(explorer.counts)
    explorer.update(terms=("N", "B", "K"))
    assert _delta(explorer, before) == {"fit": 1}
    before = dict(explorer.counts)
    explorer.update(fit_method="gmm", terms=("Q", "N", "B", "K"))  # the defaults: cached
    assert _delta(explorer, before) == {}
    explorer.update(fit_method="none")
    assert explorer.view().fit is None
    assert _delta(explorer, before) == {}


def test_tau_grid_change_reruns_the_allan_stages_only(explorer):
    explorer.view()
    before = dict(explorer.counts)
    explorer.update(taus="octave")
    assert _delta(explorer, before) == {"allan": 1, "fit": 1, "allan_filtered": 1}
    before = dict(explorer.counts)
    explorer.update(per_decade=5)  # ignored by the octave grid: same cache entry
    assert _delta(explorer, before) == {}
    explorer.update(taus="log", per_decade=10)  # the first grid again
    assert _delta(explorer, before) == {}


def test_log_and_axis_changes_read_each_log_once(explorer):
    explorer.view()
    loads = explorer.counts["load"]
    for log in ("static_short", "ratetable", "static_long", "static_short"):
        explorer.update(log=log)
    explorer.update(axis="y")
    assert explorer.counts["load"] == loads  # all three were read by the first view
    before = dict(explorer.counts)
    explorer.update(axis="x")
    assert _delta(explorer, before) == {}


# --------------------------------------------------------- the numbers shown


def test_views_hold_the_package_results(explorer, logs):
    view = explorer.view()
    raw = read_raw_log(logs["static_long"])
    S = model.split_zero_offset(raw.rate("x")).random  # eq. 6
    np.testing.assert_array_equal(view.series.rate, S)
    np.testing.assert_array_equal(view.series.reference, 0.0)
    direct = allan.allan_deviation(S, DT, taus="log", per_decade=10)
    np.testing.assert_array_equal(view.allan.deviation, direct.deviation)
    np.testing.assert_array_equal(view.allan.ci_high, direct.ci_high)
    fit = allan.fit_noise_terms(direct, terms=("Q", "N", "B", "K", "GM"))  # the default: gmm, the CLI's terms
    assert view.fit.angle_random_walk == fit.angle_random_walk
    kf = kalman.kalman_filter(S, 1e-6, 1e-3)
    np.testing.assert_array_equal(view.filtered.estimate, kf.estimate)
    np.testing.assert_array_equal(view.allan_filtered.deviation,
                                  allan.allan_deviation(kf.estimate, DT, taus="log").deviation)
    assert view.lowpass == kalman.equivalent_lowpass(1e-6, 1e-3, DT)


def test_rate_table_series_is_eq5_compensated_against_the_command(explorer, logs):
    table = read_raw_log(logs["ratetable"])
    J = model.split_zero_offset(read_raw_log(logs["static_short"]).rate("x")).constant
    compensated = model.compensate(table.rate("x"), J, table.temperature, table.accel_g("x"))
    run = explorer.view().table
    np.testing.assert_array_equal(run.compensated, compensated)
    np.testing.assert_array_equal(run.reference, table.reference)
    np.testing.assert_array_equal(run.filtered, kalman.kalman_filter(compensated, 1e-6, 1e-3).estimate)
    np.testing.assert_array_equal(run.smoothed, kalman.rts_smoother(compensated, 1e-6, 1e-3).estimate)
    assert run.errors["filtered"] == tracking_error(run.filtered, table.reference, DT, filter_input=compensated)
    # the command applies to the table axis only: on y the reference is 0
    explorer.update(log="ratetable", axis="y")
    series = explorer.view().series
    assert not series.has_reference
    np.testing.assert_array_equal(series.reference, 0.0)


class _MemoryLog:
    """A log held in memory, with the attributes Explorer reads from an ImuLog."""

    def __init__(self, rate, dt):
        self._rate, self.dt = rate, dt
        self.time = np.arange(rate.size) * dt
        self.reference = None
        self.temperature = np.full(rate.size, 25.0)

    def rate(self, axis):
        return self._rate

    def accel_g(self, axis):
        return np.zeros_like(self._rate)


def _nbk_fit(rate, dt):
    S = model.split_zero_offset(rate).random
    result = allan.allan_deviation(S, dt, taus="log")
    return result, allan.fit_noise_terms(result, terms=("N", "B", "K", "GM"))  # the explorer's: gmm


def test_identified_qr_from_angle_and_rate_random_walk():
    # white noise plus a strong rate random walk: the fit must find K > 0
    rate = simulate_noise_for_test(GyroNoise.from_datasheet(angle_random_walk=0.6, rate_random_walk=2000.0), 20000, seed=3)
    ex = Explorer({"memory": _MemoryLog(rate, DT)})  # q and r from the log's noise terms
    result, fit = _nbk_fit(rate, DT)
    assert fit.rate_random_walk > 0
    tuned = tuning.qr_from_fit(fit, result)  # the one rule (tests/test_tuning.py checks its closed forms)
    assert (ex.settings.q, ex.settings.r) == (tuned.q, tuned.r)
    assert ex.counts["load"] == 0  # an in-memory log is not read from disk


def test_identified_qr_takes_q_from_bias_instability_without_k(logs):
    ex = Explorer(logs, log="static_long")
    result, fit = _nbk_fit(read_raw_log(logs["static_long"]).rate("x"), DT)
    assert fit.rate_random_walk == 0 and fit.bias_instability > 0  # 10 min seeded log: K at the bound
    tc = tuning.flicker_correlation_time(fit)  # documented T_c rule (from the fitted terms)
    q, r = tuning.noise_to_qr(fit.angle_random_walk, DT, bias_instability=fit.bias_instability,
                              correlation_time=tc, gauss_markov=[(g["sigma"], g["correlation_time"])
                                                                 for g in fit.gauss_markov])
    assert ex.identified_qr() == (q, r) == (ex.settings.q, ex.settings.r)


def test_identified_qr_needs_a_fit():
    # 30 samples: 3 octave points, too few for the GMM fit (it needs 4), so no Q and R are derived
    short = simulate_noise_for_test(GyroNoise.from_datasheet(angle_random_walk=0.6), 30, seed=1)
    with pytest.raises(GyrolabError, match="only 3 Allan points about an octave apart"):
        Explorer({"short": _MemoryLog(short, DT)})
    ex = Explorer({"short": _MemoryLog(short, DT)}, q=1e-6, r=1e-3, fit_method="ols")  # given by hand
    assert ex.view().fit is not None


def simulate_noise_for_test(noise, n, seed):
    from gyrolab.simulate import simulate_noise

    return simulate_noise(n, DT, noise, rng=seed)


# ------------------------------------------------------------------ drawing


def test_draw_shows_the_view_and_updates_in_place(explorer):
    panels = explorer.draw()
    assert isinstance(panels, Panels)
    series, allan_artists, table = panels.artists
    view = explorer.view()
    t_env, y_env = envelope(view.series.time, view.series.rate, 1600)
    np.testing.assert_array_equal(series["raw"].get_ydata(), y_env)
    np.testing.assert_array_equal(series["filtered"].get_ydata(),
                                  envelope(view.series.time, view.filtered.estimate, 1600)[1])
    assert not series["reference"].get_visible()  # static log: no commanded rate
    np.testing.assert_array_equal(allan_artists["allan"].get_xdata(), view.allan.tau)
    np.testing.assert_array_equal(allan_artists["allan"].get_ydata(), view.allan.deviation)
    tau = np.asarray(allan_artists["fit"].get_xdata())
    np.testing.assert_array_equal(allan_artists["fit"].get_ydata(), np.sqrt(view.fit.predict_variance(tau)))
    labels = [t.get_text() for t in panels.axes[1].get_legend().get_texts()]
    assert any(label.startswith("N = ") and "deg/sqrt(h)" in label for label in labels)
    np.testing.assert_array_equal(table["filtered"].get_ydata(),
                                  envelope(view.table.time, view.table.filtered - view.table.reference, 1600)[1])

    n_lines = [len(ax.lines) for ax in panels.axes]
    old_filtered = series["filtered"]
    explorer.update(q=1e-4)
    explorer.draw(panels)
    assert panels.artists[0]["filtered"] is old_filtered  # the same artist, new data
    new_view = explorer.view()
    np.testing.assert_array_equal(old_filtered.get_ydata(),
                                  envelope(new_view.series.time, new_view.filtered.estimate, 1600)[1])
    for _ in range(3):
        explorer.update(fit_method="ols")
        explorer.draw(panels)
        explorer.update(fit_method="nnls")
        explorer.draw(panels)
    assert [len(ax.lines) for ax in panels.axes] == n_lines  # nothing piles up
    assert len(panels.axes[1].collections) == 1  # one confidence band


def test_moving_table_log_shows_its_reference(explorer):
    explorer.update(log="ratetable")
    panels = explorer.draw()
    ref = panels.artists[0]["reference"]
    assert ref.get_visible()
    np.testing.assert_array_equal(ref.get_ydata(), explorer.view().series.reference)


def test_negative_ols_terms_are_labelled_and_not_drawn(logs):
    ex = Explorer(logs, log="static_short", q=1e-6, r=1e-3, fit_method="ols")
    fit = ex.view().fit
    undefined = [s for s, t in fit.terms.items() if not t.defined]
    assert undefined  # seeded 100 s record: OLS on all five terms gives some A_n < 0 (as on the paper's data)
    panels = ex.draw()
    artists = panels.artists[1]
    for symbol in undefined:
        line = artists[f"term {symbol}"]
        assert line.get_label().startswith(f"{symbol}: undefined")
        assert len(line.get_xdata()) == 0
    tau = np.asarray(artists["fit"].get_xdata())
    y = np.asarray(artists["fit"].get_ydata())
    negative = fit.predict_variance(tau) <= 0
    assert np.all(np.isnan(y[negative])) and np.all(np.isfinite(y[~negative]))


def test_without_a_table_log_the_panel_says_so(logs):
    ex = Explorer({"static_short": logs["static_short"]}, q=1e-6, r=1e-3)
    view = ex.view()
    assert view.table is None
    panels = ex.draw()
    assert panels.artists[2]["note"].get_text() == "no rate-table log offered"


def test_apply_is_the_widget_callback(explorer):
    panels = explorer.draw()
    done = explorer.apply(panels, q=2e-5)
    assert done.png.startswith(PNG_SIGNATURE)
    assert done.recomputed == {"filter": 1, "allan_filtered": 1, "table": 1}
    assert "recomputed: filter" in done.status
    again = explorer.apply(panels, q=2e-5)
    assert again.recomputed == {} and "all cached" in again.status
    refused = explorer.apply(panels, q=0.0)
    assert refused.png is None and "q must be a positive" in refused.error
    assert refused.status.startswith("not changed:")
    assert explorer.settings.q == 2e-5  # a refused change leaves the settings alone


# ------------------------------------------------------------------ helpers


def test_envelope_keeps_every_extreme_in_order():
    rng = np.random.default_rng(5)
    t = np.arange(100_003) * 0.01
    y = rng.standard_normal(t.size)
    y[777] = 50.0  # a single spike must survive
    te, ye = envelope(t, y, 1000)
    assert ye.size <= 1000
    assert ye.max() == 50.0 and ye.min() == y.min()
    assert np.all(np.diff(te) >= 0)
    size = int(np.ceil(t.size / 500))  # the bucket size used for 1000 points
    for b in (0, 1, 137):
        chunk = y[b * size:(b + 1) * size]
        assert set(ye[2 * b:2 * b + 2]) == {chunk.min(), chunk.max()}
    short_t, short_y = envelope(t[:50], y[:50], 1000)
    np.testing.assert_array_equal(short_y, y[:50])


def test_bad_settings_are_refused_with_a_reason(logs):
    with pytest.raises(GyrolabError, match="unknown log 'nope'; choose one of 'static_short'"):
        Explorer(logs, log="nope", q=1e-6, r=1e-3)
    ex = Explorer(logs, log="static_short", q=1e-6, r=1e-3)
    before = ex.settings
    with pytest.raises(GyrolabError, match=r"r must be a positive finite number \[\(deg/s\)\^2\]"):
        ex.update(r=-1.0)
    with pytest.raises(GyrolabError, match="unknown tau grid 'weekly'"):
        ex.update(taus="weekly")
    with pytest.raises(GyrolabError, match="unknown setting"):
        ex.update(colour="red")
    with pytest.raises(GyrolabError, match="terms is empty"):
        ex.update(terms=())
    with pytest.raises(GyrolabError, match="per_decade must be a whole number"):
        ex.update(per_decade=2.5)
    assert ex.settings == before
    with pytest.raises(GyrolabError, match="max_points must be a whole number >= 4"):
        envelope([0.0, 1.0], [0.0, 1.0], 2)
    with pytest.raises(GyrolabError, match="logs must be a non-empty dict"):
        Explorer({}, q=1e-6, r=1e-3)


def test_fast_log_ticks_labels_in_plain_text():
    import matplotlib.figure

    ax = matplotlib.figure.Figure().add_subplot()
    ax.plot([0.1, 1000.0], [1e-4, 1.0])
    fast_log_ticks(ax)
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert ax.xaxis.get_major_formatter()(0.01, 0) == "0.01"
    assert ax.xaxis.get_minor_formatter()(20.0, 0) == ""
    with pytest.raises(GyrolabError, match="unknown which"):
        fast_log_ticks(ax, "z")


# ------------------------------------------------------------------ notebook


@pytest.mark.notebook
def test_explore_notebook_runs_headless(tmp_path):
    import nbformat
    import papermill as pm

    source = paths.NOTEBOOK_DIR / "explore.ipynb"
    out = tmp_path / "explore.ipynb"
    # the short log keeps it quick; without a front end the widgets are inert and nothing waits for them
    pm.execute_notebook(str(source), str(out), parameters={"log": "static_short"},
                        cwd=str(paths.NOTEBOOK_DIR), progress_bar=False, kernel_name="python3")
    nb = nbformat.read(out, as_version=4)
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) == 2  # the static default view and the temperature view of data/raw/thermal, once each
    assert any("application/vnd.jupyter.widget-view+json" in o.get("data", {}) for o in outputs)
    # the numbers cell: formatted tables, not a raw frame
    assert any("<h4>Kalman filter</h4>" in o.get("data", {}).get("text/html", "") for o in outputs)
    # the temperature view's numbers: the committed warm-up's fit (the explorer's log, static_short, has none)
    assert any("<h4>Temperature term of thermal (eq. 3)" in o.get("data", {}).get("text/html", "") for o in outputs)


# ------------------------------------------------------------------ log changes and the widgets


def test_a_log_change_re_derives_q_and_r_and_says_so(explorer):
    assert (explorer.settings.q, explorer.settings.r) == (1e-6, 1e-3)  # given by hand
    explorer.update(log="static_short")
    # the same rule as Explorer(q=None, r=None) on that log: kalman.qr_from_fit of its N, B, K fit
    fresh = Explorer(explorer.logs, log="static_short")
    assert (explorer.settings.q, explorer.settings.r) == (fresh.settings.q, fresh.settings.r)
    assert "re-derived" in explorer.note and "'static_short'" in explorer.note
    explorer.update(q=2e-6)  # not a log change: nothing re-derived
    assert explorer.settings.q == 2e-6 and explorer.note is None
    explorer.update(log="static_long", q=3e-6, r=4e-3)  # Q and R given with the change: kept
    assert (explorer.settings.q, explorer.settings.r) == (3e-6, 4e-3)


def test_a_log_without_noise_terms_keeps_q_and_r_and_says_why(logs, tmp_path):
    # 30 samples: too few octave points for the GMM fit, so no Q and R to derive
    n = 30
    sim = simulate_log(np.zeros((n, 3)), DT, bias=BIAS, temperature=np.full(n, 25.0), acceleration=[0.0, 0.0, 1.0],
                       noise=GyroNoise.from_datasheet(rate_random_walk=20000.0), rng=4)
    write_raw_log(tmp_path / "walk", sim.frame, make_meta(DT, description="walk", provenance={"generator": "tests/test_explore.py", "seed": 4}),
                  read_only=False)
    ex = Explorer({"static_short": logs["static_short"], "walk": tmp_path / "walk.csv"},
                  log="static_short", q=1e-6, r=1e-3, fit_method="none")  # no fit of 30 samples drawn
    ex.update(log="walk")
    assert (ex.settings.q, ex.settings.r) == (1e-6, 1e-3)
    assert ex.note.startswith("Q and R kept (log 'walk': only 3 Allan points about an octave apart")
    panels = ex.draw()
    assert ex.apply(panels, axis="y").status.startswith("Q and R kept (log 'walk'")


def test_controls_snap_back_a_refused_change_and_follow_a_re_derived_q(logs):
    from gyrolab.explore import SLIDERS, Controls

    ex = Explorer(logs, log="static_long", q=1e-6, r=1e-3)
    controls = Controls(ex, ex.draw())
    terms = controls.widgets["terms"]
    before = terms.value
    terms.value = ()  # deselect every term
    assert terms.value == before == ex.settings.terms  # the selector agrees with the plot
    assert controls.status.value.startswith("not changed: terms is empty")
    controls.widgets["log"].value = "static_short"  # a log change moves the Q and R sliders
    assert controls.widgets["q"].value == ex.settings.q != 1e-6
    assert controls.widgets["r"].value == ex.settings.r
    assert "re-derived" in controls.status.value
    # every identified Q and R lies on the sliders' scales, so none is clipped
    for name in logs:
        fresh = Explorer(logs, log=name)
        for key in ("q", "r"):
            low, high, step = SLIDERS[key]
            assert low <= math.log10(getattr(fresh.settings, key)) <= high, (name, key)
            assert step <= 0.1 and (high - low) / step >= 100  # a step is at most a 26 % change


def test_the_zoomable_allan_panel_follows_the_controls(logs):
    # an ipympl widget (zoom, pan, cursor readout in the browser) holding the Allan panel's own lines,
    # redrawn in place with every change; and the formatted numbers follow the same change
    if importlib.util.find_spec("ipympl") is None:  # not imported here: ipympl selects its backend on import
        pytest.skip("ipympl is not installed (the [lab] extra)")
    import matplotlib

    from gyrolab.explore import Controls

    before = matplotlib.rcParams._get_backend_or_none()
    ex = Explorer(logs, log="static_long", q=1e-6, r=1e-3)
    controls = Controls(ex, ex.draw())
    assert matplotlib.rcParams._get_backend_or_none() == before  # the reader's pyplot backend left as it was
    assert type(controls.allan).__name__ == "Canvas" and controls.allan in controls.ui.children
    (ax,) = controls.allan.figure.axes
    allan_line = next(line for line in ax.get_lines() if line.get_label().startswith("before the filter"))
    np.testing.assert_array_equal(allan_line.get_ydata(), ex.view().allan.deviation)
    controls.widgets["log"].value = "static_short"
    np.testing.assert_array_equal(allan_line.get_ydata(), ex.view().allan.deviation)  # the same line, new data
    assert ex.settings.log == "static_short"
    assert controls.numbers.value == ex.numbers_html()
    assert Controls(ex, ex.draw(), zoomable=False).allan is None


def test_no_title_is_clipped_on_the_rate_table_log(explorer):
    explorer.update(log="ratetable")
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    panels = explorer.draw()
    fig = panels.figure
    renderer = FigureCanvasAgg(fig).get_renderer()
    box = fig.bbox
    for ax in panels.axes:
        title = ax.title.get_window_extent(renderer)
        assert title.x0 >= box.x0 and title.x1 <= box.x1, ax.get_title()
        assert title.y1 <= box.y1, ax.get_title()


def test_the_term_table_is_units_names():
    from gyrolab import explore, units

    assert not hasattr(explore, "NOISE_TERMS")
    assert explore.TERMS == tuple(units.NAMES)  # what the term selector offers
    # the default fit is the command line's (gyrolab characterize: settings' terms, GM candidates for gmm)
    from gyrolab.characterize.options import Settings

    assert explore.ExplorerSettings(log="x").terms == Settings().terms == units.DEFAULT_TERMS


def test_the_numbers_follow_the_view_formatted(explorer):
    view = explorer.view()
    tables = explorer.numbers()
    kf = tables["Kalman filter"]["rows"]
    assert kf[0] == ["Q", explorer.settings.q, "(deg/s)^2"] and kf[1] == ["R", explorer.settings.r, "(deg/s)^2"]
    assert kf[3] == ["time constant", view.lowpass.time_constant, "s"]
    (terms_title,) = [t for t in tables if t.startswith("Noise terms")]
    rows = {row[0]: row for row in tables[terms_title]["rows"]}
    n_value, n_sigma, n_unit = view.fit.terms["N"].in_units("datasheet")
    assert rows["angle_random_walk (N)"] == ["angle_random_walk (N)", n_value, n_sigma, None, n_unit]
    assert set(tables["Rate table, against the commanded rate"]["columns"]) == {"series", "RMSE [deg/s]", "lag [s]"}
    html = explorer.numbers_html()
    assert f"<td>{n_value:.4g}</td>" in html  # 4 significant digits, not a frame's 16
    explorer.update(q=1e-3)  # the numbers follow the controls
    assert explorer.numbers()["Kalman filter"]["rows"][0][1] == 1e-3
    explorer.update(fit_method="none")
    assert not any(t.startswith("Noise terms") for t in explorer.numbers())



def test_a_term_not_seen_is_labelled_by_its_upper_limit(explorer):
    # characterize's wording: "Q < X arcsec", never "Q = 0 arcsec"
    panels = explorer.draw()
    fit = explorer.view().fit
    unseen = [t for t in fit.terms.values() if t.upper_limit is not None and not t.value]
    assert unseen  # the fixture's 6000-sample log shows neither Q nor K
    labels = [line.get_label() for line in panels.axes[1].get_lines()]
    for term in unseen:
        limit, unit = term.upper_limit_in("datasheet")
        assert f"{term.symbol} < {limit:.3g} {unit} (not seen)" in labels
    assert not any(label.startswith(f"{t.symbol} = 0 ") for t in unseen for label in labels)


# ------------------------------------------------------------------ the temperature view

#: The warm-up's temperature coefficient, the truth the view's slope is checked against. [(deg/s)/degC]
THERMAL_SLOPE = 0.008


def _write_warmup(folder, name, seed, n=3000):
    """A static warm-up, 15 -> 40 degC (time constant 100 s), bias linear in T at THERMAL_SLOPE (eq. 3's form)."""
    from dataclasses import replace

    t = np.arange(n) * DT
    temperature = 40.0 - 25.0 * np.exp(-t / 100.0)
    spec = replace(model.MPU3050, temp_coefficient=THERMAL_SLOPE)
    sim = simulate_log(np.zeros((n, 3)), DT, bias=BIAS, temperature=temperature, acceleration=[0.0, 0.0, 1.0],
                       noise=NOISE, spec=spec, rng=seed)
    meta = make_meta(DT, description=name, provenance={"generator": "tests/test_explore.py", "seed": seed}, spec=spec)
    write_raw_log(folder / name, sim.frame, meta, read_only=False)
    return folder / f"{name}.csv"


@pytest.fixture(scope="module")
def warm_logs(tmp_path_factory, logs):
    folder = tmp_path_factory.mktemp("explore_warmup")
    return {**logs, "warmup": _write_warmup(folder, "warmup", 21)}


@pytest.fixture(scope="module")
def warm(warm_logs):
    """One explorer on the warm-up for the tests that only read it (the fit is the slow part)."""
    ex = Explorer(warm_logs, log="warmup", q=1e-6, r=1e-3)
    ex.thermal()
    return ex


def test_the_temperature_view_holds_fit_thermals_numbers(warm, warm_logs):
    from gyrolab.allan.dynamic import dynamic_allan_deviation
    from gyrolab.explore_thermal import thermal_tables
    from gyrolab.thermal import fit_thermal
    from gyrolab.thermal_compensated import compensation_allan

    raw = read_raw_log(warm_logs["warmup"])
    direct = fit_thermal(raw.temperature, raw.gyro, dt=raw.dt)  # gyrolab thermal's call, every axis
    gains = compensation_allan(direct, raw.gyro, raw.temperature, raw.dt)
    for axis in "xyz":
        view = warm.thermal(axis=axis)
        assert view.message is None
        a, b = view.axis_fit, direct.axes[axis]
        assert (a.order, a.chosen_by) == (b.order, "bic")
        np.testing.assert_array_equal(a.polynomial.coefficients, b.polynomial.coefficients)
        np.testing.assert_array_equal(a.polynomial.covariance, b.polynomial.covariance)
        assert (a.slope_25, a.slope_25_sigma) == (b.slope_25, b.slope_25_sigma)
        np.testing.assert_array_equal(view.compensation.raw, gains[axis].raw)
        np.testing.assert_array_equal(view.compensation.compensated, gains[axis].compensated)
        # the simulation's truth: bias linear in T at 0.008 (deg/s)/degC on every axis; 4 sigma (the fit's
        # sigmas are calibrated to about 1-sigma coverage 0.7-0.8, docs/thermal.md) fails by chance < 1e-4
        assert abs(a.slope_25 - THERMAL_SLOPE) <= 4.0 * a.slope_25_sigma, axis
    view = warm.thermal(axis="y")
    duration = raw.n_samples * raw.dt
    dyn = dynamic_allan_deviation(raw.gyro["y"], raw.dt, duration / 10.0, duration / 20.0)  # the command's defaults
    np.testing.assert_array_equal(view.dynamic_raw.deviation, dyn.deviation)
    after = dynamic_allan_deviation(direct.compensate(raw.gyro, raw.temperature)["y"], raw.dt, duration / 10.0,
                                    duration / 20.0)
    np.testing.assert_array_equal(view.dynamic_compensated.deviation, after.deviation)
    # what compensation buys at the longest tau: the warm-up's drift, 0.2 deg/s over the sweep, is gone
    assert view.compensation.compensated[-1] < 0.5 * view.compensation.raw[-1]
    tables = thermal_tables(view)
    (term_title,) = [t for t in tables if t.startswith("Temperature term of warmup")]
    rows = {row[0]: row for row in tables[term_title]["rows"]}
    assert rows["y"][2:5] == [direct.axes["y"].slope_25, direct.axes["y"].slope_25_sigma,
                              direct.axes["y"].slope_25 / 0.1]  # the datasheet's eq. 3 coefficient


def test_the_temperature_panels_draw_the_fit(warm):
    view = warm.thermal(axis="x")
    panels = warm.draw_thermal(axis="x")
    fit_line = panels.artists["bias"]["fit"]
    np.testing.assert_array_equal(fit_line.get_ydata(), view.axis_fit.polynomial(fit_line.get_xdata()))
    np.testing.assert_array_equal(panels.artists["allan"]["compensated"].get_ydata(), view.compensation.compensated)
    mesh = panels.artists["dynamic"]["raw"]
    np.testing.assert_array_equal(np.ma.filled(mesh.get_array(), np.nan).ravel(),
                                  view.dynamic_raw.deviation.T.ravel())
    assert panels.key == ("warmup", "x", "auto")
    assert panels.png().startswith(PNG_SIGNATURE)
    n_axes = len(panels.figure.axes)
    warm.draw_thermal(panels, axis="z")  # a redraw replaces the panels, never adds to them
    assert len(panels.figure.axes) == n_axes and panels.key == ("warmup", "z", "auto")


def test_the_order_control_refits_only_the_temperature_view(warm_logs):
    from gyrolab.thermal import fit_thermal

    ex = Explorer(warm_logs, log="warmup", q=1e-6, r=1e-3)
    ex.view()
    ex.thermal()
    before = dict(ex.counts)
    ex.update(q=2e-6)  # a filter setting: the temperature view is cached
    ex.thermal()
    assert "thermal" not in _delta(ex, before) and "thermal_dynamic" not in _delta(ex, before)
    before = dict(ex.counts)
    ex.update(axis="y", q=2e-6, r=1e-3)
    ex.thermal()  # the fit holds every axis: only the axis's dynamic Allan deviation is new
    assert {k: v for k, v in _delta(ex, before).items() if k.startswith("thermal")} == {"thermal_dynamic": 1}
    before = dict(ex.counts)
    ex.update(thermal_order=2)
    assert _delta(ex, before) == {}  # nothing else depends on it, and the view is computed when asked
    view = ex.thermal()
    assert _delta(ex, before) == {"thermal": 1, "thermal_dynamic": 1}
    raw = read_raw_log(warm_logs["warmup"])
    fixed = fit_thermal(raw.temperature, raw.gyro, dt=raw.dt, order=2)
    assert view.axis_fit.order == 2 and view.axis_fit.chosen_by == "given"
    np.testing.assert_array_equal(view.axis_fit.polynomial.coefficients, fixed.axes["y"].polynomial.coefficients)
    for bad in (6, True, "cubic"):
        with pytest.raises(GyrolabError, match="unknown thermal order"):
            ex.update(thermal_order=bad)
    assert ex.settings.thermal_order == 2


def test_without_a_temperature_the_view_says_so_in_one_line(warm_logs):
    from gyrolab.explore_thermal import thermal_tables

    memory = _MemoryLog(simulate_noise_for_test(NOISE, 2000, seed=2), DT)
    memory.temperature = None  # a table read without its temperature column
    ex = Explorer({**warm_logs, "memory": memory}, log="static_short", q=1e-6, r=1e-3)
    said = {
        "static_short": "no temperature view for log 'static_short': the temperature is constant (25 degC)",
        "ratetable": "no temperature view for log 'ratetable': it is a rate-table run",
        "memory": "no temperature view for log 'memory': the log records no temperature",
    }
    for name, start in said.items():
        view = ex.thermal(log=name)
        assert view.message.startswith(start) and "\n" not in view.message
        assert view.axis_fit is None and thermal_tables(view) == {}
        assert html.unescape(ex.thermal_numbers_html(log=name)) == f"<p>{view.message}</p>"
        panels = ex.draw_thermal(log=name)
        assert panels.artists["message"]["text"].get_text().replace("\n", " ") == view.message
        assert panels.png().startswith(PNG_SIGNATURE)


def test_a_table_read_with_its_temperature_column_is_offered(tmp_path):
    from gyrolab.io import read_imu_log
    from gyrolab.thermal import fit_thermal
    from gyrolab.thermal_log import read_thermal_log

    n = 3000
    t = np.arange(n) * DT
    temperature = 40.0 - 25.0 * np.exp(-t / 100.0)
    rng = np.random.default_rng(8)
    frame = pd.DataFrame({"t [s]": t, **{f"g{a} [deg/s]": 0.01 * (temperature - 25.0) + 0.02 * rng.standard_normal(n)
                                         for a in "xyz"}, "temp_degC": temperature})
    frame.to_csv(tmp_path / "warm.csv", index=False)
    tlog = read_thermal_log(tmp_path / "warm.csv", temperature_column="temp_degC")
    direct = fit_thermal(tlog.temperature, tlog.log.gyro, dt=tlog.log.dt)
    # the table's ImuLog read with its column (what explore.ipynb passes), or a ThermalLog: the same view
    logs = {"imulog": read_imu_log(tmp_path / "warm.csv", temperature_column="temp_degC"), "thermallog": tlog}
    ex = Explorer(logs, q=1e-6, r=1e-3)
    for name in logs:
        view = ex.thermal(log=name)
        np.testing.assert_array_equal(view.axis_fit.polynomial.coefficients, direct.axes["x"].polynomial.coefficients)
        # the table's truth: 0.01 (deg/s)/degC on every axis, white noise only (the fit's sigmas hold, docs/thermal.md)
        assert abs(view.axis_fit.slope_25 - 0.01) <= 4.0 * view.axis_fit.slope_25_sigma


def test_the_controls_redraw_the_temperature_view_when_it_changes(warm_logs):
    from gyrolab.explore import Controls

    ex = Explorer(warm_logs, log="warmup", q=1e-6, r=1e-3)
    controls = Controls(ex, ex.draw(), zoomable=False)
    assert controls.thermal_image in controls.ui.children and controls.thermal_numbers.value.startswith("<h4>")
    first = controls.thermal_image.value
    done = controls.change(q=3e-6)
    assert done.thermal_png is None and controls.thermal_image.value == first  # a filter setting: not redrawn
    controls.widgets["thermal_order"].value = 1
    assert ex.settings.thermal_order == 1 and controls.thermal_panels.key == ("warmup", "x", 1)
    assert controls.thermal_image.value != first and "1 (given)" in controls.thermal_numbers.value
    assert controls.thermal_image.layout.display is None
    controls.widgets["log"].value = "static_short"  # no temperature sweep: the one line instead of the figure
    assert html.unescape(controls.thermal_numbers.value).startswith("<p>no temperature view for log 'static_short'")
    assert controls.thermal_image.layout.display == "none"
    assert Controls(ex, ex.draw(), zoomable=False, thermal=False).thermal_image is None
