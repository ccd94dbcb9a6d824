"""Free-running phones: what each phone's AR app tells the host about itself.

Stands in for the phone data stream (`patterntrack_cli.phone_stream`): every phone's
app streams its own world pose, in its own AR world, at the scene's step rate. The
host needs it twice: the observer's pose puts its module's estimates in the
observer's AR world, and every phone's motion tells which emitter track is which
phone (`session.PhoneNames`, `patterntrack.peer_identity`).

An AR world is gravity-aligned with an origin and heading of its own (where the
session started), so phone p's stream is

    T_worldP_phone(t) = X_p T_table_phone(t) dT(t)

with X_p a random turn about the vertical and shift, T_table_phone the simulator's
truth (the phone body is its LiDAR projector's frame: the demo's phones are bare
projectors) and dT the AR tracking's error: a drift growing at DRIFT_M_PER_S along a
direction of its own plus per-sample jitter. The parameters are plausible values for
a hand-held ARKit session over seconds, not measured. Times are scene seconds, the
scene's clock starting at its first step.
"""

from __future__ import annotations

import math

import numpy as np

from .emission_scene import STEP_HZ
from .scene import device_name, projector_pose

JITTER_M = 0.002  # per-sample position jitter, m (1 sigma per axis)
JITTER_RAD = math.radians(0.1)  # per-sample rotation jitter (1 sigma per axis)
DRIFT_M_PER_S = 0.003  # slow drift of the AR world against the room, m/s


class PhoneApps:
    """The AR streams of the `n` phones of a scene that starts at scene geometry time
    `t0` (s): sample k of every stream is at scene time k / STEP_HZ."""

    def __init__(self, n: int, seed: int, t0: float):
        from patterntrack.rigid_motion import exp_rotation

        self.n, self.seed, self.t0 = n, seed, t0
        rng = np.random.default_rng([seed & 0xFFFFFFFF, 71])
        self.world = []  # X_p: the table frame in phone p's AR world, 4x4
        self.drift = []  # unit direction of each world's drift
        for _ in range(n):
            X = np.eye(4)
            X[:3, :3] = exp_rotation(np.array([0.0, 0.0, rng.uniform(-math.pi, math.pi)]))
            X[:3, 3] = rng.uniform(-2.0, 2.0, 3)
            self.world.append(X)
            d = rng.normal(size=3)
            self.drift.append(d / np.linalg.norm(d))
        self.fed = 0  # samples already given to the host, per stream
        self._samples: dict[tuple[int, int], tuple[float, np.ndarray]] = {}

    def sample(self, phone: int, k: int) -> tuple[float, np.ndarray]:
        """(scene s, T_worldP_phone 4x4) of phone `phone`'s k-th stream sample."""
        if (phone, k) not in self._samples:
            self._samples[(phone, k)] = self._render(phone, k)
        return self._samples[(phone, k)]

    def _render(self, phone: int, k: int) -> tuple[float, np.ndarray]:
        from patterntrack.rigid_motion import exp_rotation

        from ..session import se3

        t = k / STEP_HZ
        P = projector_pose(phone, self.n, self.t0 + t, self.seed)
        T = self.world[phone] @ se3(P.R, P.t)
        rng = np.random.default_rng([self.seed & 0xFFFFFFFF, 73, phone, k])
        dT = np.eye(4)
        dT[:3, :3] = exp_rotation(rng.normal(0.0, JITTER_RAD, 3))
        dT[:3, 3] = rng.normal(0.0, JITTER_M, 3)
        T = T @ dT
        T[:3, 3] += DRIFT_M_PER_S * t * self.drift[phone]
        return t, T

    def pose_at(self, phone: int, t: float) -> np.ndarray:
        """Phone `phone`'s streamed pose nearest scene time t (s): its latest sample."""
        return self.sample(phone, max(0, int(math.floor(t * STEP_HZ + 1e-9))))[1]

    def feed_until(self, names, t: float) -> None:
        """Give `names` (session.PhoneNames) every stream's samples up to scene time t."""
        last = int(math.floor(t * STEP_HZ + 1e-9))
        for k in range(self.fed, last + 1):
            for p in range(self.n):
                names.add_phone(device_name(p), *self.sample(p, k))
        self.fed = max(self.fed, last + 1)
