"""Speech capture with an adaptive energy threshold (the paper's E(t) rule).

Audio is cut into frames of ``frame_s`` every ``hop_s``; the frame energy
E(t) is the mean square of the samples (full scale = 1) within the speech
band ``band_hz`` (150-4000 Hz, from the frame's spectrum). The noise floor N
starts as the ``floor_percentile``-th percentile of the energies (a file), or
of the first ``calibration_s`` (a stream), and then tracks the frames outside
speech (quick down, slow up). The threshold is

    theta(t) = factor * N(t) + margin

Capture starts when E(t) > theta for ``min_speech_s`` in a row (onset = the
first of those frames) and stops once E(t) <= theta for ``hangover_s`` in a
row (offset = the end of the last frame above theta). The returned segment
adds ``preroll_s`` before the onset and ``postroll_s`` after the offset, so
the recogniser hears the weak edges of the first and last words.

No onset at all raises :class:`edgs_jax.errors.NoSpeechError`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Iterable, Iterator

import numpy as np

from edgs_jax.errors import AudioDeviceError, InputError, NoSpeechError
from edgs_jax.voice.audio import SAMPLE_RATE_HZ, StreamResampler, load_asr_audio, pcm_to_float


@dataclass(frozen=True)
class CaptureParams:
    """Parameters of the energy detector (seconds; energies as mean square, full scale 1).

    frame_s, hop_s: analysis frame length and step.
    factor, margin: threshold = factor * noise floor + margin (factor 3 is ~4.8 dB above the
        floor; margin keeps digital silence and faint hiss from triggering, 1e-6 is -60 dBFS).
    floor_percentile: percentile of a file's frame energies taken as its initial noise floor.
    calibration_s: a stream's first seconds used for its initial floor (assumed not speech).
    floor_up, floor_down: per-frame smoothing of the floor toward a quieter (down) or louder
        (up) non-speech frame; slow up so the floor does not climb into speech.
    min_speech_s: E above threshold this long in a row starts capture (rejects clicks).
    hangover_s: E at or below threshold this long in a row stops capture.
    preroll_s, postroll_s: audio kept before the onset and after the offset.
    max_speech_s: a segment is cut here even without a pause.
    band_hz: E(t) counts the frame's energy in this band only (the speech band: hum, rumble
        and the slow wander of 1/f noise below it, and hiss above it, do not trigger capture).
    """

    frame_s: float = 0.020
    hop_s: float = 0.010
    factor: float = 3.0
    margin: float = 1e-6
    floor_percentile: float = 10.0
    calibration_s: float = 0.25
    floor_up: float = 0.02
    floor_down: float = 0.3
    min_speech_s: float = 0.06
    hangover_s: float = 0.45
    preroll_s: float = 0.15
    postroll_s: float = 0.15
    max_speech_s: float = 15.0
    band_hz: tuple = (150.0, 4000.0)

    def __post_init__(self):
        if not 0 < self.hop_s <= self.frame_s:
            raise InputError(f"need 0 < hop_s <= frame_s, got hop_s={self.hop_s}, frame_s={self.frame_s}")
        if self.factor < 1.0 or self.margin < 0.0:
            raise InputError(f"need factor >= 1 and margin >= 0, got factor={self.factor}, margin={self.margin}")
        if not 0.0 <= self.floor_percentile <= 100.0:
            raise InputError(f"floor_percentile must be in [0, 100], got {self.floor_percentile}")


@dataclass(frozen=True)
class Capture:
    """A captured utterance.

    pcm: (n,) int16 16 kHz mono, the segment from ``segment_start_s`` to ``segment_stop_s``.
    start_s, stop_s: detected speech onset and offset in the source, seconds.
    noise_floor, threshold: the floor and threshold (mean-square energy) at the onset.
    """

    pcm: np.ndarray
    start_s: float
    stop_s: float
    segment_start_s: float
    segment_stop_s: float
    noise_floor: float
    threshold: float

    @property
    def duration_s(self) -> float:
        return self.pcm.size / SAMPLE_RATE_HZ


def _band_energy(frames: np.ndarray, params: "CaptureParams") -> np.ndarray:
    """Mean-square energy of each frame (rows, float full scale) within the speech band:
    Parseval over the rFFT bins from ``band_hz[0]`` to ``band_hz[1]``."""
    flen = frames.shape[1]
    spec = np.fft.rfft(frames, axis=1)
    f = np.fft.rfftfreq(flen, 1.0 / SAMPLE_RATE_HZ)
    keep = (f >= params.band_hz[0]) & (f <= params.band_hz[1])
    # mean square = (|X_0|^2 + 2 sum_k |X_k|^2 (+ |X_nyq|^2)) / flen^2; band bins are interior
    return 2.0 * np.sum(np.abs(spec[:, keep]) ** 2, axis=1) / flen**2


def frame_energies(pcm: np.ndarray, params: CaptureParams = CaptureParams()) -> np.ndarray:
    """Speech-band energy E(t) of each frame of int16 ``pcm`` (n,) -> (frames,)."""
    x = pcm_to_float(pcm)
    flen, hop = round(params.frame_s * SAMPLE_RATE_HZ), round(params.hop_s * SAMPLE_RATE_HZ)
    if x.size < flen:
        x = np.concatenate([x, np.zeros(flen - x.size)])
    n = 1 + (x.size - flen) // hop
    idx = np.arange(flen)[None, :] + hop * np.arange(n)[:, None]
    return _band_energy(x[idx], params)


class EnergyDetector:
    """Streaming start/stop detector over frame energies; feed frames one at a time."""

    def __init__(self, params: CaptureParams, initial_floor: float):
        self.p = params
        self.floor = float(initial_floor)
        self.onset: int | None = None  # frame index of the speech onset
        self.offset: int | None = None  # frame index one past the last loud frame
        self.onset_floor = self.floor
        self._run_loud = self._run_quiet = 0
        self._min_frames = max(1, round(params.min_speech_s / params.hop_s))
        self._hang_frames = max(1, round(params.hangover_s / params.hop_s))
        self._max_frames = round(params.max_speech_s / params.hop_s)

    def threshold(self) -> float:
        return self.p.factor * self.floor + self.p.margin

    def push(self, k: int, energy: float) -> bool:
        """Feeds frame ``k``'s energy; returns True once the segment has ended."""
        loud = energy > self.threshold()
        if self.onset is None:
            self._run_loud = self._run_loud + 1 if loud else 0
            if self._run_loud >= self._min_frames:
                self.onset, self.offset, self.onset_floor = k - self._min_frames + 1, k + 1, self.floor
                return False
            if not loud:  # track the floor outside speech: quick down, slow up
                rate = self.p.floor_down if energy < self.floor else self.p.floor_up
                self.floor += rate * (energy - self.floor)
            return False
        if loud:
            self.offset, self._run_quiet = k + 1, 0
        else:
            self._run_quiet += 1
        return self._run_quiet >= self._hang_frames or k + 1 - self.onset >= self._max_frames


def _segment(pcm: np.ndarray, det: EnergyDetector, origin_s: float = 0.0) -> Capture:
    p = det.p
    hop = p.hop_s
    start_s = det.onset * hop
    stop_s = (det.offset - 1) * hop + p.frame_s
    a = max(0, round((start_s - p.preroll_s) * SAMPLE_RATE_HZ))
    b = min(pcm.size, round((stop_s + p.postroll_s) * SAMPLE_RATE_HZ))
    return Capture(
        pcm=pcm[a:b].copy(), start_s=origin_s + start_s, stop_s=origin_s + min(stop_s, pcm.size / SAMPLE_RATE_HZ),
        segment_start_s=origin_s + a / SAMPLE_RATE_HZ, segment_stop_s=origin_s + b / SAMPLE_RATE_HZ,
        noise_floor=det.onset_floor, threshold=p.factor * det.onset_floor + p.margin,
    )


def _no_speech(what: str, det: EnergyDetector, peak: float) -> NoSpeechError:
    return NoSpeechError(
        f"no speech in {what}: no {det.p.min_speech_s * 1000:.0f} ms stretch rose above the adaptive "
        f"threshold {det.threshold():.2e} (noise floor {det.floor:.2e} x {det.p.factor} + {det.p.margin:.0e}; "
        f"loudest frame {peak:.2e}, mean square, full scale 1)"
    )


def capture_pcm(pcm: np.ndarray, params: CaptureParams = CaptureParams()) -> Capture:
    """First utterance in 16 kHz mono int16 ``pcm`` (n,); NoSpeechError if there is none."""
    pcm = np.asarray(pcm)
    if pcm.ndim != 1 or pcm.dtype != np.int16:
        raise InputError(f"capture_pcm wants 16 kHz mono int16 samples (n,), got {pcm.dtype} {pcm.shape}")
    if pcm.size == 0:
        raise InputError("capture_pcm got no samples")
    energy = frame_energies(pcm, params)
    det = EnergyDetector(params, float(np.percentile(energy, params.floor_percentile)))
    for k, e in enumerate(energy):
        if det.push(k, float(e)):
            break
    if det.onset is None:
        raise _no_speech("the audio", det, float(energy.max()))
    return _segment(pcm, det)


def capture_wav(path: str | os.PathLike, params: CaptureParams = CaptureParams()) -> Capture:
    """First utterance in a WAV file (any rate, any channels); NoSpeechError if there is none."""
    return capture_pcm(load_asr_audio(path), params)


def capture_stream(blocks: Iterable[np.ndarray], params: CaptureParams = CaptureParams()) -> Capture:
    """First utterance from an iterable of 16 kHz mono int16 blocks (any block size), decided
    as the audio arrives: the initial floor comes from the first ``calibration_s``; stops
    reading once the hangover ends. NoSpeechError if the blocks run out first."""
    flen, hop = round(params.frame_s * SAMPLE_RATE_HZ), round(params.hop_s * SAMPLE_RATE_HZ)
    calib = max(flen, round(params.calibration_s * SAMPLE_RATE_HZ))
    buf = np.zeros(0, np.int16)
    det, k, peak = None, 0, 0.0
    for block in blocks:
        buf = np.concatenate([buf, np.asarray(block, np.int16).reshape(-1)])
        if det is None:
            if buf.size < calib:
                continue
            det = EnergyDetector(params, float(np.percentile(frame_energies(buf[:calib], params), 50.0)))
        while k * hop + flen <= buf.size:
            e = float(_band_energy(pcm_to_float(buf[k * hop : k * hop + flen])[None, :], params)[0])
            peak = max(peak, e)
            done = det.push(k, e)
            k += 1
            if done:
                return _segment(buf, det)
    if det is not None and det.onset is not None:
        return _segment(buf, det)
    if det is None:
        raise NoSpeechError(f"no speech: the stream ended after {buf.size / SAMPLE_RATE_HZ:.2f} s, "
                            f"before the {params.calibration_s} s noise calibration")
    raise _no_speech("the stream", det, peak)


def _microphone_blocks(seconds: float, device, block_s: float) -> Iterator[np.ndarray]:
    try:
        import sounddevice as sd
    except (ImportError, OSError) as exc:  # OSError: the PortAudio library itself is missing
        raise AudioDeviceError(
            "microphone capture needs the sounddevice package and PortAudio "
            "(pip install sounddevice; Debian/Ubuntu: apt-get install libportaudio2); "
            f"capture_wav works without them ({exc})"
        ) from exc
    try:
        info = sd.query_devices(device, "input")
        rate = int(info["default_samplerate"])
        block = round(block_s * rate)
        stream = sd.InputStream(samplerate=rate, channels=1, dtype="float32", device=device, blocksize=block)
    except Exception as exc:  # sounddevice raises PortAudioError or ValueError for a missing device
        raise AudioDeviceError(f"no usable audio input device {device!r}: {exc}") from exc
    resampler = StreamResampler(rate, SAMPLE_RATE_HZ)
    with stream:
        for _ in range(int(np.ceil(seconds / block_s))):
            data, _overflowed = stream.read(block)
            y = resampler.push(data[:, 0])
            yield np.clip(np.round(y * 32767.0), -32768, 32767).astype(np.int16)


def capture_microphone(
    seconds: float = 10.0, device=None, params: CaptureParams = CaptureParams(), block_s: float = 0.05
) -> Capture:
    """First utterance from a microphone (sounddevice, optional), listening at most ``seconds``.
    Stay quiet for the first ``params.calibration_s`` (noise calibration)."""
    return capture_stream(_microphone_blocks(seconds, device, block_s), params)

