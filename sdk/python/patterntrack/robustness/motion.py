"""Hand-held motion: smooth sway plus physiological tremor, about a rest pose.

Sway: per axis a sum of three sinusoids (0.15-0.8 Hz, random phases and
weights), scaled so that the mean speed over the sequence is the target (metres
per second for the position, radians per second for the rotation vector).
Tremor: one sinusoid per axis at 8-12 Hz, 0.4 mm and 0.08 deg amplitude (after
the scaling, so it adds to the speed as real tremor does).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TREMOR_POSITION_M = 0.4e-3
TREMOR_ANGLE_RAD = np.radians(0.08)


def so3_exp(w: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1.0 - np.cos(th)) / th**2 * (K @ K)


@dataclass(frozen=True)
class _Wave:
    freq: np.ndarray  # (3, k) Hz
    phase: np.ndarray  # (3, k) radians
    amp: np.ndarray  # (3, k)

    def __call__(self, t: float) -> np.ndarray:
        return (self.amp * np.sin(2 * np.pi * self.freq * t + self.phase)).sum(axis=1)


def _sway(rng, duration: float, mean_speed: float) -> _Wave:
    freq = rng.uniform(0.15, 0.8, (3, 3))
    phase = rng.uniform(0, 2 * np.pi, (3, 3))
    amp = rng.normal(0.0, 1.0, (3, 3))
    w = _Wave(freq, phase, amp)
    ts = np.linspace(0.0, duration, max(8, int(duration * 240)))
    path = np.array([w(t) for t in ts])
    speed = np.linalg.norm(np.diff(path, axis=0), axis=1).sum() / duration
    return _Wave(freq, phase, amp * (mean_speed / max(speed, 1e-12)))


def _tremor(rng, amplitude: float) -> _Wave:
    return _Wave(
        rng.uniform(8.0, 12.0, (3, 1)),
        rng.uniform(0, 2 * np.pi, (3, 1)),
        np.full((3, 1), amplitude),
    )


class HandHeld:
    """Pose of a hand-held device at time t: R(t) = exp(w(t)) R0, c(t) = c0 + d(t)."""

    def __init__(self, rng, R0, c0, duration, speed_mps, turn_radps) -> None:
        self.R0, self.c0 = R0, c0
        self.move = _sway(rng, duration, speed_mps)
        self.turn = _sway(rng, duration, turn_radps)
        self.shake = _tremor(rng, TREMOR_POSITION_M)
        self.twitch = _tremor(rng, TREMOR_ANGLE_RAD)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        d = self.move(t) - self.move(0.0) + self.shake(t)
        w = self.turn(t) - self.turn(0.0) + self.twitch(t)
        return so3_exp(w) @ self.R0, self.c0 + d
