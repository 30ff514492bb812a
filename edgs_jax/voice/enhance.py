"""Noise suppression before recognition: a decision-directed Wiener filter.

The short-time spectrum (512-sample frames, 50% overlap, square-root Hann
windows: perfect reconstruction) is scaled per bin by the Wiener gain
G = xi / (1 + xi), where the a-priori SNR xi follows the decision-directed
rule xi(t) = a G(t-1)^2 gamma(t-1) + (1 - a) max(gamma(t) - 1, 0),
gamma = |X|^2 / N the a-posteriori SNR and N the noise power per bin. The
gain is floored at ``gain_floor`` so that residual noise stays smooth
(no "musical" tones). N is a low percentile of each bin's power over the
audio given (speech is sparse in time and frequency, so most bins hold noise
alone) or the mean over a stretch known to be noise (:func:`noise_power`).
"""

from __future__ import annotations

import numpy as np

from edgs_jax.errors import InputError

FRAME, HOP = 512, 256
_WINDOW = np.sqrt(np.hanning(FRAME + 1)[:FRAME])  # periodic sqrt-Hann: overlap-add of squares is 1


def _spectra(x: np.ndarray) -> np.ndarray:
    """(n,) float -> (frames, FRAME // 2 + 1) complex spectra of its whole windowed frames (hop HOP)."""
    n = 1 + (x.size - FRAME) // HOP
    idx = np.arange(FRAME)[None, :] + HOP * np.arange(n)[:, None]
    return np.fft.rfft(x[idx] * _WINDOW, axis=1)


def _stft(x: np.ndarray) -> np.ndarray:
    """(n,) float -> (frames, FRAME // 2 + 1) complex, zero-padded to whole frames."""
    return _spectra(np.concatenate([np.zeros(HOP), x, np.zeros(FRAME + (-x.size) % HOP)]))


def _istft(spec: np.ndarray, n: int) -> np.ndarray:
    frames = np.fft.irfft(spec, FRAME, axis=1) * _WINDOW
    out = np.zeros(HOP * (spec.shape[0] - 1) + FRAME)
    for k, f in enumerate(frames):
        out[k * HOP : k * HOP + FRAME] += f
    return out[HOP : HOP + n]


def noise_psd(pcm: np.ndarray, percentile: float = 20.0) -> np.ndarray:
    """Noise power per bin (FRAME // 2 + 1,) of int16 ``pcm``: the bins' ``percentile``-th
    percentile over frames, scaled to the mean of an exponential (chi-square, 2 dof) variable."""
    power = np.abs(_stft(np.asarray(pcm, np.float64))) ** 2
    return np.percentile(power, percentile, axis=0) / -np.log1p(-percentile / 100.0)


def noise_power(pcm: np.ndarray) -> np.ndarray:
    """Mean power per bin (FRAME // 2 + 1,) over the whole frames of int16 ``pcm`` (n,), a stretch
    known to hold noise alone (n >= FRAME)."""
    x = np.asarray(pcm, np.float64)
    if x.ndim != 1 or x.size < FRAME:
        raise InputError(f"noise_power needs mono samples (n,) with n >= {FRAME}, got shape {x.shape}")
    return np.mean(np.abs(_spectra(x)) ** 2, axis=0)  # unpadded: zero frames would bias it down


def denoise(
    pcm: np.ndarray, noise: np.ndarray | None = None, smoothing: float = 0.98, gain_floor: float = 0.2
) -> np.ndarray:
    """Wiener-filtered int16 (n,) of int16 ``pcm`` (n,); ``noise``: per-bin noise power or None
    to estimate it from ``pcm`` itself."""
    pcm = np.asarray(pcm)
    if pcm.ndim != 1 or pcm.dtype != np.int16:
        raise InputError(f"denoise wants mono int16 samples (n,), got {pcm.dtype} {pcm.shape}")
    if pcm.size == 0:
        return pcm.copy()
    spec = _stft(pcm.astype(np.float64))
    n_psd = noise_psd(pcm) if noise is None else np.asarray(noise, np.float64)
    if n_psd.shape != (spec.shape[1],):
        raise InputError(f"noise power must have shape ({spec.shape[1]},), got {n_psd.shape}")
    n_psd = np.maximum(n_psd, 1e-3)
    gamma = np.abs(spec) ** 2 / n_psd  # (frames, bins)
    gain = np.empty_like(gamma)
    prev = np.ones(spec.shape[1])  # G(t-1)^2 gamma(t-1), initialised as 0 dB a-priori SNR
    for t in range(spec.shape[0]):
        xi = smoothing * prev + (1.0 - smoothing) * np.maximum(gamma[t] - 1.0, 0.0)
        g = np.maximum(xi / (1.0 + xi), gain_floor)
        gain[t] = g
        prev = g**2 * gamma[t]
    y = _istft(spec * gain, pcm.size)
    return np.clip(np.round(y), -32768, 32767).astype(np.int16)
