"""Spectral lines: the sinusoid and oscillator components (gyrolab.noise_models eqs. 5-6), their line search in
the Welch spectrum (gyrolab.lines), and the fit with them (gyrolab.gmm).

References are independent of the code under test: IEEE Std 952 Annex C's sinusoid term, the Toeplitz
quadratic forms of the sampled autocovariance (Isserlis), numpy's own FFT periodogram, scipy.signal.welch, and
Monte Carlo over explicit seeds with tolerances from its own sampling error.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal
from scipy.linalg import toeplitz

from gyrolab import lines
from gyrolab import noise_models as nm
from gyrolab.errors import GyrolabError
from gyrolab.gmm import fit_gmm, octave_avar
from gyrolab.lines import Line, Spectrum, find_lines, segment_length
from gyrolab.simulate import GyroNoise, first_order_lowpass, round_to_lsb, simulate_noise

DT = 0.01


def complex_ar1_line(n, shape, variance, rng, burn=4000):
    """The real part of z_k = phi z_(k-1) + e_k: autocovariance variance * rho^|k| cos(theta k), exactly."""
    phi = shape.phi(DT)
    e = (rng.standard_normal(n + burn) + 1j * rng.standard_normal(n + burn)) * math.sqrt(
        variance * (1.0 - abs(phi) ** 2))
    return signal.lfilter([1.0], [1.0, -phi], e).real[burn:]


def sinusoid(n, f0, rms, rng):
    return math.sqrt(2.0) * rms * np.cos(2.0 * math.pi * f0 * DT * np.arange(n) + rng.uniform(0, 2 * math.pi))


# ---------------------------------------------------------------- eq. 6 and eq. 1 for lines


def test_sinusoid_mean_avar_is_ieee_952_for_the_sampled_record():
    # IEEE Std 952 C.2.6: sigma^2 = Omega0^2 (sin^2(pi f0 tau) / (pi f0 tau))^2 for a continuous sinusoid;
    # point-sampled, the amplitude an interval average sees is Omega0 * sinc, hence Omega0 / sinc(f0 dt) here
    f0, rms = 17.3, 0.4
    tau = DT * 2.0 ** np.arange(12)
    omega0 = math.sqrt(2.0) * rms / np.sinc(f0 * DT)
    ieee = omega0**2 * (np.sin(math.pi * f0 * tau) ** 2 / (math.pi * f0 * tau)) ** 2
    got = nm.mean_avar("SIN", tau, DT, nm.LineShape(f0), rms**2)
    np.testing.assert_allclose(got, ieee, rtol=1e-9)


@pytest.mark.parametrize("tc", [None, 0.3, 40.0])
def test_line_mean_avar_equals_the_toeplitz_quadratic_form(tc):
    # E[avar(m)] = h^T R h / (2 m^2), R the Toeplitz autocovariance a rho^|k| cos(theta k) of 2m samples
    shape, a = nm.LineShape(7.7, tc), 0.3
    rho = 1.0 if tc is None else math.exp(-DT / tc)
    ms = np.array([1, 2, 3, 8, 50, 300])
    got = nm.mean_avar("OSC" if tc else "SIN", ms * DT, DT, shape, a)
    for m, g in zip(ms, got):
        k = np.arange(2 * m)
        R = a * toeplitz(rho**k * np.cos(2 * math.pi * shape.frequency * DT * k))
        h = np.concatenate((-np.ones(m), np.ones(m)))
        assert g == pytest.approx(h @ R @ h / (2.0 * m * m), rel=1e-8, abs=1e-14 * a), m


# ---------------------------------------------------------------- eq. 2 with lines


def _forms(n, ms):
    out = []
    for m in ms:
        T = n - 2 * m + 1
        D = np.zeros((T, n))
        for i in range(T):
            D[i, i:i + m] -= 1.0
            D[i, i + m:i + 2 * m] += 1.0
        out.append(D.T @ D * DT**2 / (2.0 * (m * DT) ** 2 * T))
    return out


def test_line_covariance_equals_the_quadratic_forms_it_states():
    # exactly summed regime (n = 300): noise R_e (white + AR(1)), an oscillator R_o (Gaussian: full Isserlis,
    # its own variance beyond the overlap by eq. 7) and a sinusoid R_s (cross terms only: 2 tr(A R B R) -
    # 2 tr(A R_s B R_s), its amplitude not being random). Left out by eq. 2: the lines' cross terms beyond the
    # filters' overlap with the Gauss-Markov term, whose contrast there is smooth over the lines' periods
    # (T_c 2 s against periods of 5-11 samples): they are the tolerance.
    n, ms = 300, np.array([1, 2, 3, 5, 8, 13])
    N, gm, tc_gm = 1e-4, 2e-5, 2.0
    osc, sin = nm.LineShape(21.0, 0.03), nm.LineShape(9.1)
    a_osc, a_sin = 4e-3, 6e-3
    k = np.arange(n)
    Re = toeplitz(gm * math.exp(-DT / tc_gm) ** k)
    Re[np.diag_indices(n)] += N / DT
    Ro = toeplitz(a_osc * math.exp(-DT / osc.time_constant) ** k * np.cos(2 * math.pi * osc.frequency * DT * k))
    Rs = toeplitz(a_sin * np.cos(2 * math.pi * sin.frequency * DT * k))
    R = Re + Ro + Rs
    forms = _forms(n, ms)
    ref = np.array([[2.0 * np.trace(A @ R @ B @ R) - 2.0 * np.trace(A @ Rs @ B @ Rs) for B in forms]
                    for A in forms])
    got = nm.avar_covariance([("N", N, None), ("GM", gm, tc_gm), ("OSC", a_osc, osc), ("SIN", a_sin, sin)],
                             ms, n, DT)
    scale = np.sqrt(np.outer(np.diag(ref), np.diag(ref)))
    assert np.max(np.abs(got - ref) / scale) < 1e-4  # the cross terms left out: measured 4e-6


@pytest.mark.parametrize("kind,shape", [("SIN", nm.LineShape(17.3)), ("OSC", nm.LineShape(17.3, 0.3))])
def test_line_covariance_matches_monte_carlo(kind, shape):
    # 400 records of white noise + a line 4x its variance; the variance of each avar estimate at 4.5 of its
    # Monte Carlo standard errors (from the sample's 4th moment), means at 4.5 standard errors
    n, reps, N2, a = 2**14, 400, 1.0, 4.0
    rng = np.random.default_rng(20261222)
    samples = []
    for _ in range(reps):
        w = rng.standard_normal(n) * math.sqrt(N2 / DT)
        y = sinusoid(n, shape.frequency, math.sqrt(a), rng) if kind == "SIN" else complex_ar1_line(n, shape, a, rng)
        samples.append(octave_avar(w + y, DT)[1])
    samples = np.array(samples)
    ms = 2 ** np.arange(samples.shape[1])
    C = nm.avar_covariance([("N", N2, None), (kind, a, shape)], ms, n, DT)
    mu = nm.mean_avar("N", ms * DT, DT, None, N2) + nm.mean_avar(kind, ms * DT, DT, shape, a)
    sd = np.sqrt(np.diag(C))
    assert np.all(np.abs(samples.mean(0) - mu) < 4.5 * sd / math.sqrt(reps)), samples.mean(0) / mu
    dev = samples - samples.mean(0)
    var = np.mean(dev**2, axis=0)
    se_var = np.sqrt((np.mean(dev**4, axis=0) - var**2) / reps)
    assert np.all(np.abs(var - sd**2) < 4.5 * se_var), var / sd**2


# ---------------------------------------------------------------- the spectrum and the line search


def test_spectrum_in_blocks_is_scipy_welch():
    rng = np.random.default_rng(3)
    x = rng.standard_normal(50_001)
    whole = Spectrum(DT, 1024, 0.0).add(x)
    blocks = Spectrum(DT, 1024, 0.0)
    for part in np.array_split(x, 37):
        blocks.add(part)
    f, ref = signal.welch(x, fs=1.0 / DT, window="hann", nperseg=1024, noverlap=512, detrend=False)
    # the same segments as scipy (its last full one too), so the averages agree to float32 rounding
    np.testing.assert_allclose(whole.frequency, f)
    np.testing.assert_allclose(whole.psd, ref, rtol=1e-5)  # single-precision transforms (lines.py)
    np.testing.assert_allclose(blocks.psd, whole.psd, rtol=1e-12)  # the same segments, the same sums
    assert blocks.segments == whole.segments == (x.size - 1024) // 512 + 1


@pytest.mark.parametrize("n, blocks, read_only", [(60_000, 1, False), (300_000, 7, True), (1_100_000, 1, True),
                                                   (1_100_000, 3, False)])
def test_compiled_spectrum_and_floor_equal_the_numpy_ones_bit_for_bit(monkeypatch, n, blocks, read_only):
    # the kernels of gyrolab._lines_kernels stand in for lines.py's numpy expressions above a size: both paths
    # must give the same bits, or a log's lines would depend on its length's side of the threshold
    rng = np.random.default_rng(n)
    x = rng.standard_normal(n) + sinusoid(n, 17.3, 0.3, rng)
    x[n // 3] = 1e39  # beyond float32: inf in both paths' segments

    def spectrum(compiled):
        monkeypatch.setattr(lines, "_COMPILED_FROM", 1 if compiled else 10**12)
        monkeypatch.setattr(lines, "_COMPILED_FLOOR_FROM", 1 if compiled else 10**12)
        spec = Spectrum(DT, segment_length(n), float(np.mean(x)))
        for part in np.array_split(x, blocks):
            part = part.copy()
            part.flags.writeable = not read_only
            spec.add(part)
        clean = np.where(np.isfinite(spec.psd), spec.psd, 1.0)
        return spec.psd, lines.floor(clean, spec.frequency), lines.floor(clean, spec.frequency, clean > 1.2)

    for numpy_path, compiled_path in zip(spectrum(False), spectrum(True)):
        assert np.array_equal(numpy_path, compiled_path, equal_nan=True)
    x[n // 3] = 0.0
    found = []
    for limit in (10**12, 1):
        monkeypatch.setattr(lines, "_COMPILED_FROM", limit)
        monkeypatch.setattr(lines, "_COMPILED_FLOOR_FROM", limit)
        found.append(find_lines(x, DT))
    assert found[0] == found[1] and len(found[0]) == 1  # the sinusoid, found alike


@pytest.mark.parametrize("f0", [5.3, 17.0, 44.1])
def test_a_sinusoid_is_found_with_its_frequency_and_power(f0):
    rng = np.random.default_rng(int(f0 * 10))
    n, rms = 2**19, 0.05
    noise = simulate_noise(n, DT, GyroNoise(angle_random_walk=0.02, bias_instability=0.002), rng)
    lines = find_lines(noise + sinusoid(n, f0, rms, rng), DT)
    assert len(lines) == 1
    line = lines[0]
    df = 1.0 / (DT * segment_length(n))
    assert abs(line.frequency - f0) < df  # within a bin
    assert line.kind == "SIN" and line.width == 0.0
    # power: the Hann window's excess summed over the line's bins; the floor's sampling error over them
    assert line.power == pytest.approx(rms**2, rel=0.1)


def test_an_oscillator_is_found_with_its_width():
    rng = np.random.default_rng(11)
    n = 2**20
    shape = nm.LineShape(23.0, 1.0 / (math.pi * 0.8))  # FWHM 0.8 Hz
    x = simulate_noise(n, DT, GyroNoise(angle_random_walk=0.02), rng) + complex_ar1_line(n, shape, 0.02, rng)
    (line,) = find_lines(x, DT)
    assert line.kind == "OSC"
    assert line.frequency == pytest.approx(23.0, abs=0.05)
    assert line.width == pytest.approx(0.8, rel=0.25)  # read off the bins at half the peak: a few bins' grain
    assert line.shape.time_constant == pytest.approx(1.0 / (math.pi * line.width))


def test_no_line_in_noise_without_one():
    # the search's family-wise level is 1e-3 per spectrum: over these 24 spectra, a false alarm has
    # probability ~2.4 %, and these seeds have none; smooth shapes (low-pass roll-off, flicker and random
    # walk rising at low frequency, rounding) must not be mistaken for lines
    found = []
    for seed in range(8):
        rng = np.random.default_rng(seed)
        x = simulate_noise(2**18, DT, GyroNoise(angle_random_walk=0.02, bias_instability=0.003,
                                                rate_random_walk=0.0005), rng)
        found += [find_lines(x, DT), find_lines(first_order_lowpass(x, DT, 0.02), DT),
                  find_lines(round_to_lsb(first_order_lowpass(x, DT, 0.005), 0.02), DT)]
    assert not any(found)


def test_short_records_have_no_spectrum_to_search():
    assert find_lines(np.random.default_rng(0).standard_normal(1000), DT) == ()


# ---------------------------------------------------------------- the fit with a line


def test_a_modelled_line_gives_n_and_its_rms_within_their_sigmas():
    # white + flicker + a 17.3 Hz oscillator 8x the floor: without the line every model is rejected by far; with it
    # (its frequency and width as the spectrum measured them, 0.2 % and 10 % off here) the misfit is a few
    # times the noise, and N and the line's variance are within 3 of their stated (inflated) sigmas
    rng = np.random.default_rng(5)
    n, N, B = 2**20, 0.04, 0.005
    shape = nm.LineShape(17.3, 0.3)
    a = 0.05
    x = simulate_noise(n, DT, GyroNoise(angle_random_walk=N, bias_instability=B), rng) + complex_ar1_line(
        n, shape, a, rng)
    tau, v = octave_avar(x, DT)
    plain = fit_gmm(tau, v, n, DT)
    lines = find_lines(x, DT)
    assert [line.kind for line in lines] == ["OSC"]
    fit = fit_gmm(tau, v, n, DT, lines=[line.shape for line in lines])
    assert "OSC" in fit.model
    # rejected by far with every point: the shortest taus dropped or a model error added (G6)
    assert plain.model_error > 0 or plain.rolloff.startswith("excluded")
    assert fit.model_error == 0.0 and fit.J / fit.dof < 5
    n_hat, n_se = fit.coefficient("N")
    assert abs(math.sqrt(n_hat) - N) < 3 * n_se / (2 * N)
    (osc,) = [c for c in fit.components if c.kind == "OSC"]
    assert osc.frequency == lines[0].frequency
    assert abs(osc.coefficient - a) < 3 * osc.coefficient_error


def test_fit_gmm_refuses_lines_it_cannot_model():
    tau, v = DT * 2.0 ** np.arange(10), 1.0 / (DT * 2.0 ** np.arange(10))
    with pytest.raises(GyrolabError, match="Nyquist"):
        fit_gmm(tau, v, 100_000, DT, lines=[nm.LineShape(60.0)])
    with pytest.raises(GyrolabError, match="LineShape"):
        fit_gmm(tau, v, 100_000, DT, lines=[Line(17.0, 0.0, 1.0, 5.0, 0.0, 0.02)])


# ---------------------------------------------------------------- a fit that degrades gracefully (G6, G3)


def test_a_curve_no_candidate_describes_gets_a_model_error_and_honest_terms():
    # a strong 9 Hz line left out of the fit (as when the search cannot see it), fitted without Q (which an
    # unseen high line resembles beyond a few periods): every candidate is rejected by far, dropping the
    # shortest taus is not enough, and the model-error floor (G6) must say so, bring J/dof to 1 and state an
    # uncertainty of N that covers the white level the record has at long taus (the line's white part
    # included), which the model's own precision does not
    rng = np.random.default_rng(8)
    n, N, B, a = 2**20, 0.04, 0.005, 0.3
    shape = nm.LineShape(9.0, 0.5)
    x = simulate_noise(n, DT, GyroNoise(angle_random_walk=N, bias_instability=B), rng) + complex_ar1_line(
        n, shape, a, rng)
    n_eff = math.sqrt(N**2 + a * nm.line_white_level(shape, DT))
    tau, v = octave_avar(x, DT)
    fit = fit_gmm(tau, v, n, DT, terms=("N", "B", "K", "GM"))
    assert fit.model_error > 0.1 and any("rejected by far" in note for note in fit.notes)
    assert fit.J / fit.dof == pytest.approx(1.0, abs=0.5)  # the floor's purpose, up to the reselection
    n_hat, n_var = fit.coefficient("N")
    sd = n_var / (2 * math.sqrt(n_hat))
    assert abs(math.sqrt(n_hat) - n_eff) < 3 * sd  # measured 2.4 sigma: an honest, wide uncertainty
    modelled = fit_gmm(tau, v, n, DT, terms=("N", "B", "K", "GM"), lines=[shape])
    # modelled, the line keeps its own white part, and N is the sensor's white noise alone
    assert modelled.model_error == 0 and abs(math.sqrt(modelled.coefficient("N")[0]) / N - 1) < 0.01


def test_b_upper_limit_is_never_above_the_curves_own_bound():
    # B's Allan variance (the flicker plateau) lies below the whole curve, so its one-sided 95 % limit is at
    # most min(v + 1.645 sigma) / (2 ln 2 / pi) (G3); a record whose curve still falls at its longest taus
    rng = np.random.default_rng(4)
    n = 3 * 10**5
    x = simulate_noise(n, DT, GyroNoise(angle_random_walk=0.5), rng)
    tau, v = octave_avar(x, DT)
    fit = fit_gmm(tau, v, n, DT)
    assert "B" in fit.upper_limits
    bound = np.min(fit.avar + 1.645 * np.sqrt(np.diag(fit.sigma) * fit.inflation)) / (2 * math.log(2) / math.pi)
    assert fit.upper_limits["B"] <= bound * (1 + 1e-12)
    assert fit.upper_limits["B"] >= 0.2 * bound  # and not vanishingly below it: it is a limit, not a value


def test_fits_that_cannot_model_a_line_leave_out_the_taus_it_spoils():
    # nnls and ols have no line term: the cluster times where the line's own Allan variance exceeds 1 % of
    # the curve's are left out and said so; N then comes from the taus the line does not reach
    from gyrolab.allan import LINE_SPOIL, GyrolabWarning, allan_deviation, fit_noise_terms

    rng = np.random.default_rng(21)
    n, N = 2**19, 0.04
    x = simulate_noise(n, DT, GyroNoise(angle_random_walk=N, bias_instability=0.004), rng) + sinusoid(
        n, 17.3, 0.25, rng)
    result = allan_deviation(x, DT, taus="log")
    lines = find_lines(x, DT)
    for method in ("nnls", "ols"):
        if method == "nnls":  # the re-weighted fit says when its model misses the curve; the line does that
            with pytest.warns(GyrolabWarning, match="fits the Allan curve poorly"):
                blind = fit_noise_terms(result, method, terms=("N", "B", "K"))
        else:
            blind = fit_noise_terms(result, method, terms=("N", "B", "K"))
        fit = fit_noise_terms(result, method, terms=("N", "B", "K"), lines=lines)
        (row,) = fit.excluded
        assert "17.3" in row["why"] and row["tau_min"] == result.tau[0]
        share = nm.mean_avar("SIN", result.tau, DT, lines[0].shape, lines[0].power) / result.variance
        assert np.all(share[result.tau > row["tau_max"]] <= LINE_SPOIL) and fit.tau[0] > row["tau_max"]
        assert abs(fit.angle_random_walk / N - 1) < 0.03 < abs(blind.angle_random_walk / N - 1)
