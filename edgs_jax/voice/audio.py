"""WAV files in and out, and conversion to the recogniser's format.

Everything downstream (capture, ASR) works on **16 kHz mono int16** PCM
(``SAMPLE_RATE_HZ``). :func:`read_wav` accepts any PCM (8/16/24/32-bit
integer) or IEEE-float WAV at any rate and channel count; :func:`to_asr_format`
mixes down and resamples with a windowed-sinc interpolator (NumPy only).
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edgs_jax.errors import InputError

SAMPLE_RATE_HZ = 16000
MIN_RATE_HZ, MAX_RATE_HZ = 8000, 384000  # below 8 kHz the speech band the model needs is gone
_FORMAT_PCM, _FORMAT_FLOAT, _FORMAT_EXTENSIBLE = 1, 3, 0xFFFE
_SINC_HALF_TAPS = 24  # one-sided length of the resampling kernel, in input samples
_RESAMPLE_CHUNK = 65536  # output samples per vectorised block (bounds memory)


@dataclass(frozen=True)
class Wav:
    """Decoded WAV: ``samples`` (n, channels) float64 in [-1, 1], ``sample_rate_hz``."""

    samples: np.ndarray
    sample_rate_hz: int

    @property
    def duration_s(self) -> float:
        return self.samples.shape[0] / self.sample_rate_hz


def _chunks(data: bytes, path: str) -> dict[bytes, bytes]:
    if len(data) < 12 or data[:4] != b"RIFF" or data[8:12] != b"WAVE":
        raise InputError(f"{path}: not a WAV file (expected a RIFF/WAVE header, got {data[:12]!r})")
    chunks, pos = {}, 12
    while pos + 8 <= len(data):
        cid, size = data[pos : pos + 4], struct.unpack("<I", data[pos + 4 : pos + 8])[0]
        body = data[pos + 8 : pos + 8 + size]  # streamed WAVs carry a bogus size: read to the end
        chunks.setdefault(cid, body)
        pos += 8 + size + (size & 1)
    for need in (b"fmt ", b"data"):
        if need not in chunks:
            raise InputError(f"{path}: WAV file has no {need.decode().strip()!r} chunk")
    return chunks


def _decode(fmt: bytes, body: bytes, path: str) -> tuple[np.ndarray, int]:
    if len(fmt) < 16:
        raise InputError(f"{path}: WAV 'fmt' chunk is {len(fmt)} bytes, expected at least 16")
    tag, channels, rate, _, align, bits = struct.unpack("<HHIIHH", fmt[:16])
    if tag == _FORMAT_EXTENSIBLE and len(fmt) >= 26:
        tag = struct.unpack("<H", fmt[24:26])[0]  # first two bytes of the sub-format GUID
    if channels < 1 or rate < 1 or align < 1:
        raise InputError(f"{path}: WAV header has channels={channels}, rate={rate}, block align={align}")
    width = align // channels
    raw = body[: len(body) // align * align]
    if tag == _FORMAT_PCM and width in (1, 2, 3, 4):
        if width == 3:
            b = np.frombuffer(raw, np.uint8).reshape(-1, 3).astype(np.int32)
            x = ((b[:, 0] | (b[:, 1] << 8) | (b[:, 2] << 16)) << 8 >> 8).astype(np.float64) / 2**23
        elif width == 1:
            x = (np.frombuffer(raw, np.uint8).astype(np.float64) - 128.0) / 128.0
        else:
            x = np.frombuffer(raw, f"<i{width}").astype(np.float64) / 2.0 ** (8 * width - 1)
    elif tag == _FORMAT_FLOAT and width in (4, 8):
        x = np.clip(np.frombuffer(raw, f"<f{width}").astype(np.float64), -1.0, 1.0)
    else:
        raise InputError(
            f"{path}: unsupported WAV encoding (format tag {tag}, {bits} bits); "
            "valid: integer PCM of 8/16/24/32 bits or 32/64-bit float"
        )
    return x.reshape(-1, channels), rate


def read_wav(path: str | os.PathLike) -> Wav:
    """Reads a WAV file; raises :class:`InputError` naming what is wrong with it."""
    path = str(path)
    if not Path(path).is_file():
        raise InputError(f"{path}: no such audio file")
    data = Path(path).read_bytes()
    chunks = _chunks(data, path)
    samples, rate = _decode(chunks[b"fmt "], chunks[b"data"], path)
    if samples.shape[0] == 0:
        raise InputError(f"{path}: WAV file holds no audio samples (empty 'data' chunk)")
    return Wav(samples=samples, sample_rate_hz=rate)


def write_wav(path: str | os.PathLike, pcm: np.ndarray, sample_rate_hz: int = SAMPLE_RATE_HZ) -> None:
    """Writes mono int16 ``pcm`` (n,) as a 16-bit PCM WAV file."""
    pcm = np.asarray(pcm)
    if pcm.ndim != 1 or pcm.dtype != np.int16:
        raise InputError(f"write_wav wants mono int16 samples of shape (n,), got {pcm.dtype} {pcm.shape}")
    body = pcm.astype("<i2").tobytes()
    header = b"RIFF" + struct.pack("<I", 36 + len(body)) + b"WAVE"
    fmt = struct.pack("<HHIIHH", _FORMAT_PCM, 1, sample_rate_hz, 2 * sample_rate_hz, 2, 16)
    Path(path).write_bytes(header + b"fmt " + struct.pack("<I", 16) + fmt + b"data" + struct.pack("<I", len(body)) + body)


def _kernel(ratio: float) -> tuple[float, int]:
    """(cutoff, one-sided taps) of the anti-aliasing sinc for output/input rate ``ratio``."""
    return 0.95 * min(1.0, ratio), int(np.ceil(_SINC_HALF_TAPS / min(1.0, ratio)))


def sinc_interpolate(x: np.ndarray, times: np.ndarray, ratio: float) -> np.ndarray:
    """Band-limited values of ``x`` (n,) at fractional sample ``times`` (m,) (zero outside),
    low-passed for output/input rate ``ratio`` (Hann-windowed sinc)."""
    cutoff, half = _kernel(ratio)
    xp = np.concatenate([np.zeros(half), np.asarray(x, np.float64), np.zeros(half + 1)])
    offsets = np.arange(-half + 1, half + 1)
    out = np.empty(times.size)
    for lo in range(0, times.size, _RESAMPLE_CHUNK):
        t = times[lo : lo + _RESAMPLE_CHUNK]
        idx = np.floor(t).astype(np.int64)[:, None] + offsets[None, :]  # (m, 2*half)
        d = t[:, None] - idx
        w = cutoff * np.sinc(cutoff * d) * (0.5 + 0.5 * np.cos(np.pi * d / (half + 1)))
        out[lo : lo + t.size] = np.sum(w * xp[np.clip(idx + half, 0, xp.size - 1)], axis=1)
    return out


def resample(x: np.ndarray, rate_in_hz: int, rate_out_hz: int) -> np.ndarray:
    """Band-limited resampling of a mono float signal ``x`` (n,) (Hann-windowed sinc).

    The cutoff is 0.95 x the lower Nyquist frequency, so downsampling does not alias.
    """
    x = np.asarray(x, np.float64)
    if rate_in_hz == rate_out_hz or x.size == 0:
        return x.copy()
    ratio = rate_out_hz / rate_in_hz
    return sinc_interpolate(x, np.arange(int(np.floor(x.size * ratio))) / ratio, ratio)


class StreamResampler:
    """Resamples a signal that arrives in blocks, giving the same samples as :func:`resample`
    on the whole signal (each output waits for the kernel's look-ahead)."""

    def __init__(self, rate_in_hz: int, rate_out_hz: int = SAMPLE_RATE_HZ):
        self.ratio = rate_out_hz / rate_in_hz
        self._half = _kernel(self.ratio)[1]
        self._x = np.zeros(0)
        self._done = 0  # outputs produced so far

    def push(self, block: np.ndarray, final: bool = False) -> np.ndarray:
        self._x = np.concatenate([self._x, np.asarray(block, np.float64).reshape(-1)])
        if self.ratio == 1.0:
            out, self._done = self._x[self._done :], self._x.size
            return out.copy()
        limit = self._x.size * self.ratio if final else (self._x.size - self._half - 1) * self.ratio
        n = max(self._done, int(np.floor(limit)))
        out = sinc_interpolate(self._x, np.arange(self._done, n) / self.ratio, self.ratio)
        self._done = n
        return out


def to_asr_format(samples: np.ndarray, sample_rate_hz: int) -> np.ndarray:
    """(n,) or (n, channels) float in [-1, 1] at any rate -> (m,) int16 at 16 kHz mono."""
    x = np.asarray(samples, np.float64)
    if x.ndim == 2:
        x = x.mean(axis=1)
    if x.ndim != 1:
        raise InputError(f"audio must be (n,) or (n, channels), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise InputError("audio holds NaN or infinite samples")
    if not MIN_RATE_HZ <= int(sample_rate_hz) <= MAX_RATE_HZ:
        raise InputError(
            f"sample rate {sample_rate_hz} Hz is outside the valid {MIN_RATE_HZ}-{MAX_RATE_HZ} Hz "
            f"(the recogniser runs at {SAMPLE_RATE_HZ} Hz; other rates are resampled)"
        )
    y = resample(x, int(sample_rate_hz), SAMPLE_RATE_HZ)
    return np.clip(np.round(y * 32767.0), -32768, 32767).astype(np.int16)


def load_asr_audio(path: str | os.PathLike) -> np.ndarray:
    """Reads a WAV file as 16 kHz mono int16 (n,), whatever its rate and channels."""
    wav = read_wav(path)
    return to_asr_format(wav.samples, wav.sample_rate_hz)


def pcm_to_float(pcm: np.ndarray) -> np.ndarray:
    """int16 (n,) -> float64 (n,) in [-1, 1)."""
    return np.asarray(pcm, np.float64) / 32768.0
