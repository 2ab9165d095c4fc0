"""Narrow spectral lines in a gyro record: found in its Welch spectrum, tested, described.

A line (IEEE Std 952's sinusoidal noise, a structural resonance, a line whose
frequency wanders) adds to the Allan variance at cluster times below a few
periods, where white noise's points are the most precise: left out of the model,
it biases N and ruins the fit. Its frequency and width are read here, where they
are sharp, and the Allan fit then estimates its variance with that shape fixed
(``SIN`` and ``OSC`` of :mod:`gyrolab.noise_models`).

The spectrum (S1) is Welch's average of Hann-windowed periodograms of half-
overlapping segments, one-sided, in [u^2 / Hz]; :class:`Spectrum` accumulates it
block by block, so a record larger than memory is read once. The segments are
transformed in single precision (the mean removed first, in double): a line
search needs the spectrum to 1e-5, and float32 halves its cost. From
``_COMPILED_FROM`` segments a block is windowed and its power summed by the kernels
of :mod:`gyrolab._lines_kernels` (and the floor's medians from ``_COMPILED_FLOOR_FROM``
bins), the same operations as the numpy expressions here: the same bits. Its floor is the
running median over a window of +-15 % in frequency (S2), taken again without
the bins raised at the 1 % level (twice): wide against a line, narrow against the
roll-off of a low-pass or the rise of flicker and random walk.
Each bin's ratio to the floor is, without a line, distributed as
``chi2(nu) / nu`` with ``nu = 2 K / (1 + 2 r^2)`` for K segments (Welch 1967;
``r = 1/6``, the Hann window's correlation at half overlap). A line (S3) is a run
of bins whose ratio is significant at ``LEVEL`` after Bonferroni's correction for
the number of bins searched and at least ``MIN_RATIO`` at its peak: its power is
the excess over the floor summed across the run (extended while the excess stays
above ``EXTEND`` of the floor), its frequency the excess-weighted mean, its width
the full width at half the peak excess, less the window's own (1.44 bins) in
quadrature; a line no wider than ``RESOLVED`` bins is a sinusoid (``SIN``), a
wider one a stochastic oscillator (``OSC``) of time constant ``1 / (pi FWHM)``.

Public API
----------
Spectrum (accumulator) -> .lines() -> tuple of Line
find_lines(rate, dt) -> tuple of Line
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from ._lazy import lazy_import
from .noise_models import LineShape

fft = lazy_import("scipy.fft")  # the segments' transforms, at the first spectrum
special = lazy_import("scipy.special")  # the bins' chi-square tail, at the first line search
_lines_kernels = lazy_import("gyrolab._lines_kernels")  # numba: large spectra only

__all__ = ["Line", "Spectrum", "find_lines", "segment_length"]

#: Family-wise false-alarm level of the line search over all bins of one spectrum.
LEVEL = 1e-3
#: Least peak-to-floor ratio of a reported line: a smaller one changes no Allan variance that matters.
MIN_RATIO = 2.0
#: A run is extended on both sides while its excess over the floor exceeds this fraction of the floor.
EXTEND = 0.1
#: Half-width of the floor's running median, as a fraction of the frequency (S2).
FLOOR_WINDOW = 0.15
#: Lines are searched from this many bins above 0 Hz (below, the floor's window holds too few bins: flicker and random
#: walk rise steeply there). 12 bins is 0.3 Hz at 100 Hz and 4096-sample segments.
LOW_BINS = 12
#: Most lines reported per axis (the strongest by power).
MAX_LINES = 3
#: A line no wider than this many bins (FWHM after the window's own) is unresolved: a sinusoid.
RESOLVED = 2.0
_HANN_FWHM_BINS = 1.44
_BATCH = 32  # segments transformed at once: 0.5 MB of float32, in cache (measured fastest of 16-128)
_HANN_OVERLAP_CORR = 1.0 / 6.0  # correlation of Hann periodograms of half-overlapping segments, ~ 0.167
#: Fewest segments in a block for which :meth:`Spectrum.add` runs the compiled kernels (gyrolab._lines_kernels, the
#: same bits; loading them costs a few ms per process, what the numpy loop spends on about 64 segments of 4096).
_COMPILED_FROM = 64
#: Fewest bins for which the floor's medians are compiled (a 2048-sample segment's spectrum and longer).
_COMPILED_FLOOR_FROM = 1025
#: Fewest unmasked bins a floor window's median is taken over (else over all its bins), in both paths. [bins]
_FLOOR_LEAST = 8


def segment_length(n):
    """Welch segment length for a record of n samples: a power of 2, n / 64 or so, between 256 and 4096."""
    target = max(n // 64, 256)
    return int(min(4096, 2 ** int(math.floor(math.log2(target)))))


@dataclass(frozen=True)
class Line:
    """A spectral line of one axis.

    Attributes
    ----------
    frequency : float
        Centre frequency f0. [Hz]
    width : float
        Full width at half maximum, the window's own removed; 0 when not
        resolved by the spectrum. [Hz]
    power : float
        Its variance in the spectrum (the excess over the floor, integrated):
        the square of its rms amplitude. [u^2]
    peak_ratio : float
        Peak of the spectrum over the floor there.
    p_value : float
        Chance of a bin at least this far above the floor without a line,
        Bonferroni-corrected for the bins searched.
    resolution : float
        The spectrum's bin width. [Hz]
    """

    frequency: float
    width: float
    power: float
    peak_ratio: float
    p_value: float
    resolution: float

    @property
    def kind(self):
        """``"SIN"`` for an unresolved line (a sinusoid), ``"OSC"`` for a resolved one."""
        return "OSC" if self.width > 0 else "SIN"

    @property
    def shape(self):
        """The :class:`gyrolab.noise_models.LineShape` the Allan fit uses: f0, and T = 1 / (pi FWHM) if resolved."""
        return LineShape(self.frequency, 1.0 / (math.pi * self.width) if self.width > 0 else None)


class Spectrum:
    """Welch's spectrum (S1) of a record given in blocks of any length.

    Parameters
    ----------
    dt : float
        Sample period. [s]
    nperseg : int
        Segment length (see :func:`segment_length`). [samples]
    mean : float
        Subtracted from every sample (the record's mean, or any estimate of
        it: a Hann-windowed segment leaks little of an offset). [u]
    """

    def __init__(self, dt, nperseg, mean=0.0):
        self.dt = float(dt)
        self.nperseg = int(nperseg)
        self.mean = float(mean)
        self._window = np.hanning(self.nperseg + 1)[:-1].astype(np.float32)  # periodic Hann
        self._scale = 2.0 * self.dt / float(np.sum(self._window.astype(np.float64) ** 2))  # one-sided [u^2/Hz]
        self._sum = np.zeros(self.nperseg // 2 + 1)
        self._carry = np.empty(0)
        self.segments = 0

    def add(self, block):
        """Feed the next samples of the record. [u]"""
        x = np.asarray(block, dtype=np.float64)
        if self._carry.size:
            x = np.concatenate((self._carry, x))
        hop = self.nperseg // 2
        count = (x.size - self.nperseg) // hop + 1 if x.size >= self.nperseg else 0
        if count >= _COMPILED_FROM and x.flags.c_contiguous:
            self._add_compiled(x, count, hop)
        elif count > 0:
            segments = sliding_window_view(x, self.nperseg)[::hop]  # a view: no copy of the record
            with np.errstate(over="ignore", invalid="ignore"):  # a value beyond float32 makes the spectrum inf
                for start in range(0, count, _BATCH):
                    seg = np.subtract(segments[start:start + _BATCH], self.mean, dtype=np.float32)
                    seg *= self._window
                    f = fft.rfft(seg, axis=1, overwrite_x=True)
                    self._sum += np.sum(f.real**2 + f.imag**2, axis=0, dtype=np.float64)
        self.segments += count
        self._carry = x[count * hop:].copy() if count > 0 else x.copy()
        return self

    def _add_compiled(self, x, count, hop):
        """What the numpy loop of :meth:`add` does, by the compiled kernels: the same bits."""
        x = x.view()
        x.flags.writeable = False  # one compiled signature, whether the record handed in is read-only or not
        batch = np.empty((_BATCH, self.nperseg), dtype=np.float32)
        scratch = np.empty(self._sum.size)
        with np.errstate(over="ignore", invalid="ignore"):  # a value beyond float32 makes the spectrum inf
            for start in range(0, count, _BATCH):
                seg = batch[:min(_BATCH, count - start)]
                _lines_kernels.windowed(x, start, hop, self.mean, self._window, seg)
                _lines_kernels.add_power(fft.rfft(seg, axis=1, overwrite_x=True), self._sum, scratch)

    @property
    def frequency(self):
        """Bin frequencies. [Hz]"""
        return np.fft.rfftfreq(self.nperseg, self.dt)

    @property
    def psd(self):
        """One-sided power spectral density. [u^2/Hz]"""
        if self.segments == 0:
            return np.full(self._sum.size, np.nan)
        out = self._sum * self._scale / self.segments
        out[0] *= 0.5
        if self.nperseg % 2 == 0:
            out[-1] *= 0.5
        return out

    def floor(self):
        """The floor the line search compares each bin with (S2), the bins a line raises left out. [u^2/Hz]"""
        return _floor(self.frequency, self.psd, _dof(self.segments))

    def lines(self):
        """The significant lines (S3), strongest first, at most :data:`MAX_LINES`."""
        return _find(self.frequency, self.psd, self.segments)


def find_lines(rate, dt, nperseg=None):
    """Narrow lines in a rate record (S1-S3).

    Parameters
    ----------
    rate : array_like, shape (n,)
        Rate samples. [u, e.g. deg/s]
    dt : float
        Sample period. [s]
    nperseg : int, optional
        Welch segment length; default :func:`segment_length`.

    Returns
    -------
    tuple of Line
        Strongest first; empty when the record is too short for a spectrum
        (fewer than 8 segments) or has no line.
    """
    x = np.asarray(rate, dtype=np.float64)
    spec = Spectrum(dt, nperseg or segment_length(x.size), float(np.mean(x)) if x.size else 0.0)
    return spec.add(x).lines()


def floor(psd, frequency, masked=None):
    """Running median of `psd` over +-FLOOR_WINDOW of each frequency (S2), at least +-8 bins, leaving out the
    bins `masked` (a line's) where enough others remain; evaluated at bins 2 % apart in frequency (at least 4
    bins) and interpolated in between (the median of so wide a window changes little from one bin to the next)."""
    n = psd.size
    df = frequency[1] - frequency[0]
    keep = np.ones(n, dtype=bool) if masked is None else ~masked
    anchors = [0]
    while anchors[-1] < n - 1:
        anchors.append(min(n - 1, anchors[-1] + max(4, int(0.02 * anchors[-1]))))
    anchors = np.array(anchors)
    half = np.maximum(np.rint(FLOOR_WINDOW * frequency[anchors] / df), 8).astype(np.int64)
    if n >= _COMPILED_FLOOR_FROM:
        values = _lines_kernels.floor_medians(np.array(psd, dtype=np.float64), np.array(keep, dtype=np.bool_),
                                              anchors.astype(np.int64), half, _FLOOR_LEAST)
    else:
        values = np.empty(anchors.size)
        for j, (i, h) in enumerate(zip(anchors, half)):
            lo, hi = max(0, i - h), min(n, i + h + 1)
            window = psd[lo:hi][keep[lo:hi]]
            values[j] = np.median(window if window.size >= _FLOOR_LEAST else psd[lo:hi])
    return np.interp(np.arange(n), anchors, values)


def _dof(segments):
    """Degrees of freedom of a Welch bin of K half-overlapping Hann segments: 2 K / (1 + 2 r^2)."""
    return 2.0 * segments / (1.0 + 2.0 * _HANN_OVERLAP_CORR**2)


def _floor(freq, psd, nu):
    """S2's floor, then again twice without the bins raised at 1 % (a wide line lifts the median)."""
    base = floor(psd, freq)
    for _ in range(2):
        raised = special.gammaincc(0.5 * nu, 0.5 * nu * psd / np.where(base > 0, base, np.inf)) < 0.01
        base = floor(psd, freq, raised)
    return base


def _find(freq, psd, segments):
    if segments < 8 or psd.size < 4 * LOW_BINS or not np.all(np.isfinite(psd)):
        return ()  # no spectrum to search (a record too short, or with values beyond single precision)
    nu = _dof(segments)
    base = _floor(freq, psd, nu)
    ratio = psd / np.where(base > 0, base, np.inf)
    searched = np.arange(psd.size) >= LOW_BINS
    searched[-4:] = False  # the Nyquist edge
    nbins = int(searched.sum())
    p = np.minimum(1.0, special.gammaincc(0.5 * nu, 0.5 * nu * ratio) * nbins)
    hit = searched & (p < LEVEL)
    df = float(freq[1] - freq[0])
    found = []
    i = 0
    n = psd.size
    while i < n:
        if not hit[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and hit[j + 1]:
            j += 1
        lo, hi = i, j
        excess = psd - base
        while lo - 1 >= LOW_BINS and excess[lo - 1] > EXTEND * base[lo - 1]:
            lo -= 1
        while hi + 1 < n - 4 and excess[hi + 1] > EXTEND * base[hi + 1]:
            hi += 1
        run = slice(lo, hi + 1)
        peak = lo + int(np.argmax(ratio[run]))
        if ratio[peak] >= MIN_RATIO:
            e = np.clip(excess[run], 0.0, None)
            power = float(np.sum(e) * df)
            f0 = float(np.sum(e * freq[run]) / np.sum(e))
            fwhm_bins = float(np.sum(e >= 0.5 * e.max()))
            width_bins = math.sqrt(max(fwhm_bins**2 - _HANN_FWHM_BINS**2, 0.0))
            width = width_bins * df if width_bins > RESOLVED else 0.0
            found.append(Line(f0, width, power, float(ratio[peak]), float(p[peak]), df))
        i = hi + 1
    found.sort(key=lambda line: -line.power)
    return tuple(found[:MAX_LINES])
