"""The zero-phase filter of the reference that feedforward inverts (``feedforward.Shaping.filter_hz``):
a reference with corners or noise asks the inverse for impulses, which its smoothing removes
without a lag, the filter's half-width being taken from the reference's future."""

from __future__ import annotations

import math

import numpy as np


class FilterError(ValueError):
    """A cutoff the filter does not take; the message says which it takes."""


# the cutoffs the reference's filter takes (Hz): at 5 Hz the Gaussian reaches 106 ms ahead beyond
# the advance, within the experiment's 0.5 s of publishing ahead with the longest dead times; near
# the 1024 Hz rate's Nyquist frequency it is one sample
FILTER_HZ = (5.0, 500.0)


def cutoff_error(filter_hz: float) -> str:
    """Why the filter does not take this cutoff ('' where it does; 0, off, is no cutoff)."""
    if FILTER_HZ[0] <= filter_hz <= FILTER_HZ[1]:  # NaN is not
        return ""
    return f"a feedforward filter of {filter_hz:g} Hz: give {FILTER_HZ[0]:g} to {FILTER_HZ[1]:g} Hz, or 0 (off)"


def gaussian_taps(filter_hz: float, dt: float) -> np.ndarray:
    """A zero-phase Gaussian low-pass, its gain 1/sqrt(2) at filter_hz (sigma = sqrt(ln 2) / (2 pi
    filter_hz)): the weights of the samples at -h..h periods, truncated at 4 sigma and summing to 1.
    Its gain falls smoothly with no ripple and no overshoot, so it bends no corner past itself."""
    why = cutoff_error(filter_hz)
    if why:
        raise FilterError(why)
    sigma = math.sqrt(math.log(2.0)) / (2.0 * math.pi * filter_hz)
    h = max(1, math.ceil(4.0 * sigma / dt))
    w = np.exp(-0.5 * (np.arange(-h, h + 1) * dt / sigma) ** 2)
    out: np.ndarray = w / w.sum()
    return out
