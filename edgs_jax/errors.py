"""Exceptions of edgs-jax. Every message names the problem and what was valid."""

from __future__ import annotations


class EdgsError(Exception):
    """Base class of every error edgs-jax raises on purpose."""


class InputError(EdgsError, ValueError):
    """An argument is malformed: wrong shape, NaN, empty mask, out of range."""


class ModelError(EdgsError):
    """A robot or object model file is missing or inconsistent."""


class UnreachableError(EdgsError):
    """The arm cannot reach a pose (no inverse-kinematics solution in limits)."""


class NoGraspError(EdgsError):
    """No candidate passed the force-closure filter; carries the best epsilon seen."""

    def __init__(self, message: str, best_epsilon: float | None = None):
        super().__init__(message)
        self.best_epsilon = best_epsilon


class NoSpeechError(EdgsError):
    """The audio holds no speech above the adaptive energy threshold."""


class RecognitionError(EdgsError):
    """Speech was captured but not recognised with enough confidence ("please repeat").

    ``text`` is the best guess that was rejected, ``confidence`` its score in [0, 1].
    """

    def __init__(self, message: str, text: str | None = None, confidence: float | None = None):
        super().__init__(message)
        self.text = text
        self.confidence = confidence


class AudioDeviceError(EdgsError, RuntimeError):
    """No usable microphone: sounddevice/PortAudio missing or no input device."""


class SynthesisError(EdgsError, RuntimeError):
    """The speech synthesiser (espeak-ng) is missing or failed."""


class ClarificationNeeded(EdgsError):
    """The request matches several objects or none; carries the question to ask."""

    def __init__(self, question: str):
        super().__init__(question)
        self.question = question


class DriverError(EdgsError):
    """A hardware driver refused a command or lost its connection."""


class HandFaultError(DriverError):
    """The hand reports a fault on some actuators; carries the state that was read.

    ``faults`` maps actuator name to (status code, error bits).
    """

    def __init__(self, message: str, state=None, faults: dict | None = None):
        super().__init__(message)
        self.state = state
        self.faults = dict(faults or {})


class SafetyEnvelopeError(InputError):
    """An arm trajectory leaves the safety envelope; nothing was sent.

    ``waypoint`` is the first offending waypoint index, ``limit`` the name of
    the limit it breaks.
    """

    def __init__(self, message: str, waypoint: int | None = None, limit: str | None = None):
        super().__init__(message)
        self.waypoint = waypoint
        self.limit = limit


class ServiceError(EdgsError):
    """An external service (e.g. a VLM endpoint) failed, or answered in a form that cannot be used."""
