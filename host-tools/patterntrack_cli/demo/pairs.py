"""What each module's tracker made of each peer, frame by frame, and the dots of a frame."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .settings import NAN3, NAN33


@dataclass
class PairTrack:
    """What module `viewer` knows about peer `peer`."""

    viewer: int
    peer: int
    tracker: object
    times: list = field(default_factory=list)  # scene time of each frame
    est: list = field(default_factory=list)  # (3,) estimated projector position, nan if none
    true: list = field(default_factory=list)  # (3,) true projector position, nan if none
    est_R: list = field(default_factory=list)  # (3, 3) estimated projector rotation, nan if none
    true_R: list = field(default_factory=list)  # (3, 3) true projector rotation, nan if none
    # Per frame, like arrivals; latency_s and link_s are nan before the module's clock sync.
    latency_s: list = field(default_factory=list)  # exposure timestamp to pose on the host
    host_s: list = field(default_factory=list)  # decode-to-pose time on the host
    link_s: list = field(default_factory=list)  # exposure timestamp to datagram received
    arrivals: list = field(default_factory=list)  # host monotonic s of each frame
    last_position: np.ndarray | None = None  # (3,) m, the latest posed frame's, module IR frame
    lap: int = 0  # --bench: the pass over the frames being tracked

    def record(
        self,
        t_scene: float,
        t_rx_ns: int,
        t_pose_ns: int,
        exposure_host_ns: int | None,
        true_Rt: tuple | None,
        est_Rt: tuple | None,
    ) -> None:
        """One frame of this pair: scene time (s), host monotonic ns of its arrival and
        of its pose, its exposure on the host clock (None before the module's clock
        sync), the true and estimated projector (R (3, 3), t (3,) m, module IR frame;
        None: none)."""
        self.times.append(t_scene)
        self.arrivals.append(t_rx_ns * 1e-9)
        self.host_s.append((t_pose_ns - t_rx_ns) * 1e-9)
        if exposure_host_ns is None:
            self.latency_s.append(math.nan)
            self.link_s.append(math.nan)
        else:
            self.latency_s.append((t_pose_ns - exposure_host_ns) * 1e-9)
            self.link_s.append((t_rx_ns - exposure_host_ns) * 1e-9)
        posed = est_Rt is not None and true_Rt is not None
        self.true.append(true_Rt[1] if true_Rt is not None else NAN3)
        self.true_R.append(true_Rt[0] if true_Rt is not None else NAN33)
        self.est.append(est_Rt[1] if posed else NAN3)
        self.est_R.append(est_Rt[0] if posed else NAN33)
        if posed:
            self.last_position = est_Rt[1]

    def errors(self, last: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(position error m, angular error rad) of every frame, or of the `last` few;
        nan where there was no estimate or no truth. Computed when asked, not per frame."""
        k = -last if last else 0
        if not self.est[k:]:
            return np.zeros(0), np.zeros(0)
        pos = np.linalg.norm(np.array(self.est[k:]) - np.array(self.true[k:]), axis=1)
        # angle of R_est^T R_true: trace = sum of the elementwise product
        c = (np.einsum("kij,kij->k", np.array(self.est_R[k:]), np.array(self.true_R[k:])) - 1) / 2
        return pos, np.arccos(np.clip(c, -1.0, 1.0))


def lifted_points(frame) -> np.ndarray:
    """The lifted 3D points (M, 3) of a decoded dot frame, metres, module camera frame."""
    pts = np.asarray(frame.points, dtype=np.float64).reshape(-1, 3)
    return pts[(np.asarray(frame.quality).reshape(-1) & 1).astype(bool)]


def dots_of(frame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pixels (N, 2), intensity (N,), lifted points (M, 3)) of a decoded dot frame."""
    uv = np.asarray(frame.pixels, dtype=np.float64).reshape(-1, 2)
    inten = np.asarray(frame.intensity, dtype=np.float64).reshape(-1)
    return uv, inten, lifted_points(frame)
