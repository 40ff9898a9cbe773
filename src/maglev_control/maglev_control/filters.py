"""Notch and low-pass filter designs of Sec. 4.2 / Fig. 10 (pure numpy/scipy).

All filters are designed in continuous time and discretised with Tustin's method
prewarped at their own characteristic frequency (the notch at its centre ``omega0``,
the Butterworth low-pass at its cutoff ``wc``), as Sec. 4.2 of the paper prescribes.
Frequencies in rad/s, sampling rates in Hz.

Default notch quality ``Q = 2`` (the paper gives none): the -3 dB stopband is
``omega0/Q`` = 471 rad/s wide, the notch attenuates by at least 20 dB over
919..966 rad/s (about +-2.5 % around 942 rad/s) and by at least 10 dB over
867..1024 rad/s (about -8 %/+9 %), so a resonance that is somewhat off 942 rad/s or
has a finite width is still suppressed, while the phase lag it adds is only
0.9 deg at 30 rad/s and 5.2 deg at 165 rad/s (the faster closed-loop pole of (8) with
c_P = 5000 1/s^2, c_D = 195 1/s). A wider notch (Q = 1) doubles that lag
(10 deg at 165 rad/s); a narrower one (Q = 5) keeps 20 dB only within +-1 %.
"""
from __future__ import annotations

from numbers import Integral, Real

import numpy as np

from .lti import LinearFilter, _check_channels, _check_frequency, _check_fs, ss_series, tustin

__all__ = ["NOTCH_Q_DEFAULT", "notch", "notch_continuous", "butterworth_lowpass",
           "butterworth_continuous", "series"]

#: Default quality of the notch, see the module docstring.
NOTCH_Q_DEFAULT = 2.0


def _check_Q(Q) -> float:
    if isinstance(Q, bool) or not isinstance(Q, Real) or not np.isfinite(Q) or Q <= 0:
        raise ValueError(f"notch quality Q must be a finite number > 0, got {Q!r}")
    return float(Q)


def notch_continuous(omega0: float = 942.0, Q: float = NOTCH_Q_DEFAULT):
    """State space of ``H(s) = (s^2 + w0^2) / (s^2 + (w0/Q) s + w0^2)`` (Tietze/Schenk, Sec. 13.8).

    Realised as the normalised prototype (``w0 = 1``, from :func:`scipy.signal.tf2ss`)
    frequency-scaled by ``s -> s/w0`` (``A = w0 A1``, ``B = w0 B1``), which keeps all matrix
    entries of order ``w0`` instead of ``w0^2``.

    Parameters
    ----------
    omega0 : float, optional
        Notch centre w0, rad/s; default 942 (the plate's mode, Remark 9).
    Q : float, optional
        Quality factor, -; the -3 dB stopband is w0/Q wide.

    Returns
    -------
    A, B, C, D : ndarray
        The continuous realisation, (2, 2), (2, 1), (1, 2), (1, 1).

    Raises
    ------
    ValueError
        If omega0 or Q is not a finite number > 0.
    """
    import scipy.signal  # here, not at import time: it costs ~1 s of start-up per process
    if isinstance(omega0, bool) or not isinstance(omega0, Real) or not np.isfinite(omega0) or omega0 <= 0:
        raise ValueError(f"notch frequency omega0 must be a finite number > 0 rad/s, got {omega0!r}")
    Q = _check_Q(Q)
    A1, B1, C1, D1 = scipy.signal.tf2ss([1.0, 0.0, 1.0], [1.0, 1.0 / Q, 1.0])
    w0 = float(omega0)
    return w0 * A1, w0 * B1, C1, D1


def notch(omega0: float = 942.0, Q: float = NOTCH_Q_DEFAULT, fs: float = 32000.0,
          channels: int = 1) -> LinearFilter:
    """Second-order notch at ``omega0`` rad/s, Tustin-discretised with prewarping at ``omega0``.

    The discrete notch has its zeros exactly on the unit circle at ``exp(+-j omega0/fs)``
    (infinite attenuation at ``omega0``), unit gain at DC and at the Nyquist frequency.

    Parameters
    ----------
    omega0 : float, optional
        Notch centre, rad/s, below the Nyquist frequency pi fs; default 942.
    Q : float, optional
        Quality factor, -; default :data:`NOTCH_Q_DEFAULT`.
    fs : float, optional
        Sampling rate, Hz; default 32000.
    channels : int, optional
        Number of identical SISO channels.

    Returns
    -------
    LinearFilter
    """
    fs = _check_fs(fs)
    _check_frequency(omega0, fs, "omega0")
    channels = _check_channels(channels)
    sysd = tustin(*notch_continuous(omega0, Q), fs=fs, prewarp=omega0)
    return LinearFilter(*sysd, channels=channels, fs=fs)


def _check_order(order) -> int:
    if isinstance(order, bool) or not isinstance(order, Integral) or order < 0:
        raise ValueError(f"filter order must be an integer >= 0, got {order!r}")
    return int(order)


def butterworth_continuous(order: int, wc: float):
    """State space of the analog Butterworth low-pass of ``order`` with cutoff ``wc`` rad/s.

    The normalised prototype comes from :func:`scipy.signal.butter` (``analog=True``,
    cutoff 1 rad/s) as first/second-order sections, each realised by
    :func:`scipy.signal.tf2ss` and cascaded (better conditioned than one companion form
    of the whole polynomial for higher orders); it is frequency-scaled by ``wc`` (``A = wc A1``,
    ``B = wc B1``) for well-scaled matrices. ``order = 0`` is the identity (D = 1, no states).

    Parameters
    ----------
    order : int
        Filter order, >= 0.
    wc : float
        Cutoff (-3 dB) frequency, rad/s.

    Returns
    -------
    A, B, C, D : ndarray
        The continuous SISO realisation with `order` states.

    Raises
    ------
    ValueError
        For a negative or non-integer order, or a cutoff that is not a finite number > 0.
    """
    import scipy.signal  # here, not at import time: it costs ~1 s of start-up per process
    order = _check_order(order)
    if isinstance(wc, bool) or not isinstance(wc, Real) or not np.isfinite(wc) or wc <= 0:
        raise ValueError(f"cutoff wc must be a finite number > 0 rad/s, got {wc!r}")
    if order == 0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1))
    sos = scipy.signal.butter(order, 1.0, btype="low", analog=True, output="sos")
    sysc = None
    for row in sos:
        a = np.trim_zeros(row[3:], "f")
        b = np.trim_zeros(row[:3], "f")  # Butterworth sections are all-pole: b = [gain]
        sec = scipy.signal.tf2ss(b, a)
        sec = (float(wc) * sec[0], float(wc) * sec[1], sec[2], sec[3])
        sysc = sec if sysc is None else ss_series(sysc, sec)
    return sysc


def butterworth_lowpass(order: int, wc: float, fs: float, channels: int = 1) -> LinearFilter:
    """Butterworth low-pass of ``order`` at ``wc`` rad/s, Tustin-discretised with prewarping at ``wc``.

    Identical (to rounding) to ``scipy.signal.butter(order, wc/(2 pi), fs=fs)``, which also
    prewarps at the cutoff. ``order = 0`` gives the identity (pass-through, no states).

    Parameters
    ----------
    order : int
        Filter order, >= 0.
    wc : float
        Cutoff frequency, rad/s, below the Nyquist frequency pi fs.
    fs : float
        Sampling rate, Hz.
    channels : int, optional
        Number of identical SISO channels.

    Returns
    -------
    LinearFilter
    """
    order = _check_order(order)
    fs = _check_fs(fs)
    _check_frequency(wc, fs, "wc")
    channels = _check_channels(channels)
    sysc = butterworth_continuous(order, wc)
    sysd = tustin(*sysc, fs=fs, prewarp=wc)
    return LinearFilter(*sysd, channels=channels, fs=fs)


def series(*filters: LinearFilter) -> LinearFilter:
    """Cascade ``filters[0] -> filters[1] -> ...`` into one :class:`LinearFilter`.

    Intended for SISO filters but works for any chain whose output and input counts
    match. All filters must have the same number of channels (and the same ``fs``, when
    set). The new filter starts from the concatenated current states of the parts.

    Parameters
    ----------
    *filters : LinearFilter
        The parts, first to last.

    Returns
    -------
    LinearFilter

    Raises
    ------
    ValueError
        If no filter is given, a part is not a LinearFilter, or the channels or rates differ.
    """
    if not filters:
        raise ValueError("series needs at least one filter")
    for f in filters:
        if not isinstance(f, LinearFilter):
            raise ValueError(f"series expects LinearFilter objects, got {type(f).__name__}")
    channels = filters[0].channels
    if any(f.channels != channels for f in filters):
        raise ValueError("all filters in a series must have the same number of channels, got "
                         f"{[f.channels for f in filters]}")
    rates = {f.fs for f in filters if f.fs is not None}
    if len(rates) > 1:
        raise ValueError(f"filters in a series must share one sampling rate, got {sorted(rates)}")
    sysd = filters[0].matrices
    for f in filters[1:]:
        sysd = ss_series(sysd, f.matrices)
    out = LinearFilter(*sysd, channels=channels, fs=rates.pop() if rates else None)
    out.set_state(np.concatenate([f.get_state() for f in filters], axis=1))
    return out
