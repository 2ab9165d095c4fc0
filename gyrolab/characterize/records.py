"""One axis of a log, as the analysis reads it: in memory over an array, or spooled to disk in blocks.

The analysis (:func:`gyrolab.characterize.pipeline.analyse_sensors`) asks an axis
these things, in this order: its spikes, to replace them, its bias steps
(:func:`gyrolab.steps.find_steps`), perhaps a segment of it, its moments (with
the spectrum, the saturation count and the samples off a near-dead axis's value
from the same pass), its Allan deviation, and to let go of its storage. :class:`ArrayAxis` answers from a NumPy array
(:func:`gyrolab.spikes.find_outliers`, :func:`gyrolab.allan.allan_deviation`);
:class:`SpooledAxis` from a :class:`gyrolab.streaming.AllanSpool` read back in
blocks, with the streaming counterparts, which give the in-memory values to the
tolerances :mod:`gyrolab.streaming` states. Both return the same types, so one
body of code analyses a log whatever its size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._lazy import lazy_import
from ..allan import allan_deviation
from ..lines import Spectrum, segment_length
from ..spikes import find_outliers, replace_outliers, spike_replacements, streaming_outliers
from ..steps import JUDGED_SAMPLES, find_steps
from ..streaming import streaming_moments

_kernels = lazy_import("gyrolab._kernels")  # numba: only computing needs it

#: Samples of an axis's start whose median is the value a near-dead axis holds (all but a few samples). [samples]
DOMINANT_SAMPLES = 64
#: Samples per block read back from a spool (the spike passes make about a dozen temporaries of a block:
#: 2^18 samples keep them near 25 MiB). [samples]
READ_BACK_SAMPLES = 1 << 18


@dataclass(frozen=True)
class Spikes:
    """The spikes of one axis.

    Attributes
    ----------
    count : int
    scale : float
        Robust standard deviation of the first difference the threshold is in. [u]
    index : ndarray of int
        Their samples, in the axis's numbering (from 0 at its first sample).
    ambiguous : int
        First differences within the streaming check's bound of the threshold (0 in memory).
    scale_bound : float or None
        Bound on `scale`'s difference from the in-memory value (None in memory). [u]
    """

    count: int
    scale: float
    index: np.ndarray
    ambiguous: int = 0
    scale_bound: float | None = None


@dataclass(frozen=True)
class Moments:
    """Mean and standard deviation of one axis, whether it is constant (or nearly), and what the same pass counted.

    Attributes
    ----------
    mean, std : float
        [u]
    constant : float or None
        The axis's only value, if every sample has it (a dead axis). [u]
    pinned : int or None
        Samples at a 16-bit full scale (None where the sensor is not read in counts).
    spectrum : gyrolab.lines.Spectrum or None
        Its Welch spectrum (the line search's input); None for a constant axis.
    dominant : float
        The median of the first :data:`DOMINANT_SAMPLES` samples: the value of an axis constant but for a
        few samples. [u]
    others : int
        Samples whose value is not `dominant`. [samples]
    """

    mean: float
    std: float
    constant: float | None
    pinned: int | None
    spectrum: Spectrum | None
    dominant: float = 0.0
    others: int = 0


class ArrayAxis:
    """An axis held in memory.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Its samples. [u]
    own : bool
        The analysis's own copy, no one else's: its Allan deviation may overwrite it
        (``allan_deviation(..., overwrite=True)``), as the last use of the samples.
    """

    def __init__(self, x, own=False):
        self.x, self.own = x, own

    def __len__(self):
        return self.x.size

    def spikes(self, threshold):
        found = find_outliers(self.x, threshold)
        return Spikes(found.count, found.scale, found.index)

    def replace(self, index):
        """Replace the samples at `index` by the median of their nearest good neighbours (in place if own)."""
        self.x = replace_outliers(self.x, index, out=self.x if self.own else None)

    def steps(self, exclude):
        """The bias steps (:func:`gyrolab.steps.find_steps`), the samples `exclude` (spikes) left out."""
        x = self.x
        return find_steps((x[i:i + JUDGED_SAMPLES] for i in range(0, x.size, JUDGED_SAMPLES)), x.size,
                          lambda lo, hi: x[lo:hi], exclude=exclude)

    def segment(self, start, stop):
        """The axis's samples ``start:stop`` as an axis (a view)."""
        return ArrayAxis(self.x[start:stop], self.own)

    def moments(self, dt, pinned):
        """The moments; `pinned(block)` counts saturated samples in a block (or returns None)."""
        x = self.x
        if x[0] == x[-1] and np.all(x == x[0]):
            return Moments(float(x[0]), 0.0, x[0], None, None, float(x[0]), 0)
        dominant = float(np.median(x[:DOMINANT_SAMPLES]))
        with np.errstate(over="ignore"):  # a value too large to square: the Allan deviation refuses the axis
            mean, std = _kernels.mean_std(x)
        return Moments(mean, std, None, pinned(x), Spectrum(dt, segment_length(x.size), mean).add(x), dominant,
                       int(np.count_nonzero(x != dominant)))

    def allan(self, dt, per_decade, confidence):
        x, self.x = self.x, None  # the last use: an own array becomes the cumulative sum
        return allan_deviation(x, dt, taus="log", per_decade=per_decade, confidence=confidence, overwrite=self.own)

    def close(self):
        self.x = None


class SpooledAxis:
    """An axis spooled to disk (:class:`gyrolab.streaming.AllanSpool`), from sample `start` to `stop`.

    Parameters
    ----------
    spool : gyrolab.streaming.AllanSpool
    start, stop : int
        The part of the spool analysed (the gap-free segment). [samples]
    """

    def __init__(self, spool, start, stop):
        self.spool, self.start, self.stop = spool, int(start), int(stop)

    def __len__(self):
        return self.stop - self.start

    def _blocks(self):
        return self.spool.blocks(self.start, self.stop, READ_BACK_SAMPLES)

    def spikes(self, threshold):
        found = streaming_outliers(self._blocks, threshold)
        rep = found.report
        return Spikes(rep.count, rep.scale, rep.index, found.ambiguous, found.scale_bound)

    def replace(self, index):
        """Replace the samples at `index` (the axis's numbering) by the median of their nearest good
        neighbours, in the spool: the same values as :func:`gyrolab.spikes.replace_outliers`."""
        self.spool.replace(index + self.start, _replacements(self.spool, self.start, self.stop, index))

    def steps(self, exclude):
        """The bias steps, as :meth:`ArrayAxis.steps` finds them (the same block means), from one pass."""
        return find_steps(self._blocks(), len(self), lambda lo, hi: self.spool.read(self.start + lo, self.start + hi),
                          exclude=exclude)

    def segment(self, start, stop):
        """The axis's samples ``start:stop`` (its numbering) as an axis on the same spool."""
        return SpooledAxis(self.spool, self.start + start, self.start + stop)

    def moments(self, dt, pinned):
        counted = [0, False]
        spectrum = [None]
        dominant, others = [None], [0]

        def passing(blocks):  # the spike count, the spectrum and the samples off the dominant value, in one pass
            for b in blocks:
                p = pinned(b)
                if p is not None:
                    counted[0] += p
                    counted[1] = True
                if spectrum[0] is None:  # its offset: the first block's mean (a Hann segment leaks little of it)
                    spectrum[0] = Spectrum(dt, segment_length(len(self)), float(np.mean(b)))
                    dominant[0] = float(np.median(b[:DOMINANT_SAMPLES]))
                spectrum[0].add(b)
                others[0] += int(np.count_nonzero(b != dominant[0]))
                yield b

        _, mean, std, low, high = streaming_moments(passing(self._blocks()))
        if low == high:
            return Moments(mean, std, low, None, None, low, 0)
        return Moments(mean, std, None, counted[0] if counted[1] else None, spectrum[0], dominant[0], others[0])

    def allan(self, dt, per_decade, confidence):
        return self.spool.allan(dt, "log", start=self.start, stop=self.stop, per_decade=per_decade,
                                confidence=confidence)

    def close(self):
        self.spool.close()  # its disk back before the next axis


def _replacements(spool, start, stop, index):
    """The ``outliers="exclude"`` values of the spikes `index` (sorted, in the segment's numbering), from their
    neighbours in the spool: the rule of :func:`gyrolab.spikes.replace_outliers`."""
    return spike_replacements(index, stop - start, lambda lo, hi: spool.read(start + lo, start + hi))
