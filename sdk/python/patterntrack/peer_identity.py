"""Which phone an emitter track belongs to, told from how both move.

A module labels each peer it sees by an emitter track (a pulse train on the
module's clock), not by a phone: nothing in the dots says whose LiDAR it is.
Every paired phone streams its own world pose (ARKit, `patterntrack_cli.phone_stream`).
The track's pose as the module sees it and the phone's own stream describe the
same body moving, each in its own world:

    T_obs(t) = T_worldO_device(t)     (observer's AR world: module pose x peer estimate)
    T_P(t)   = T_worldP_phone(t)      (candidate phone P's AR world, from its stream)

The two worlds differ by an unknown fixed transform X (T_obs = X T_P for the right
phone), so the identifier compares motions in the body's own frame, where X
cancels:

    M_obs(i, j) = T_obs(i)^-1 T_obs(j)   =   M_P(i, j) = T_P(i)^-1 T_P(j)

For the right phone both agree to within the pose noise; for another phone they
differ by that phone's own, different motion. Bodies that hold still match every
other still body, so a track is only named once its motion has told the candidates
apart by a clear margin (a log-likelihood ratio), and never while a candidate would
explain it about as well. Units: metres, seconds, radians; 4x4 homogeneous poses
(x_world = R x_body + t).
"""

from __future__ import annotations

import math
from bisect import bisect_left
from collections import deque
from dataclasses import dataclass

import numpy as np

from .rigid_motion import interpolate_pose, rotation_angle


@dataclass(frozen=True)
class IdentityParams:
    """Noise and decision thresholds (SI units)."""

    window_s: float = 10.0  # history kept per track and per phone
    step_s: float = 0.5  # spacing of the compared motions (consecutive, disjoint)
    max_gap_s: float = 0.35  # a phone pose is interpolated only between samples this close
    sigma_rot_rad: float = math.radians(1.0)  # one motion's rotation error (pose + ARKit)
    sigma_trans_m: float = 0.02  # one motion's translation error, plus the share below
    sigma_trans_share: float = 0.03  # of the motion's length (scale error, timing)
    max_mean_cost: float = 6.0  # mean cost per motion above which a phone cannot be it
    # One motion's cost counts up to this: a gross outlier (a wrong pose, a motion across
    # a relabelling, an AR relocalisation) is one poor motion, not a veto on the phone.
    max_motion_cost: float = 16.0
    min_margin: float = 20.0  # summed cost the runner-up must lose by (about e^-10)
    min_motions: int = 4  # compared motions before any decision


@dataclass(frozen=True)
class Identity:
    """The identifier's answer for one track."""

    phone: str | None  # the phone, or None while it cannot tell
    motions: int  # motions compared
    mean_cost: float  # mean normalised cost per motion of the best phone (~2 when right)
    margin: float  # summed cost by which the runner-up loses (inf: no runner-up)
    reason: str  # why no phone ("" when named)


def _relative(Ti: np.ndarray, Tj: np.ndarray) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = Ti[:3, :3].T @ Tj[:3, :3]
    M[:3, 3] = Ti[:3, :3].T @ (Tj[:3, 3] - Ti[:3, 3])
    return M


def _valid_pose(T: np.ndarray) -> bool:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        return False
    R = T[:3, :3]
    return abs(np.linalg.det(R) - 1.0) < 1e-3 and float(np.abs(R.T @ R - np.eye(3)).max()) < 1e-3


class _History:
    """Timed poses in arrival order, the last `window_s` kept."""

    def __init__(self, window_s: float) -> None:
        self.window_s = window_s
        self.t: deque[float] = deque()
        self.T: deque[np.ndarray] = deque()

    def add(self, t: float, T: np.ndarray) -> None:
        if self.t and t <= self.t[-1]:
            return  # out of order or repeated: the newest sample stands
        self.t.append(t)
        self.T.append(np.array(T, dtype=np.float64))
        while self.t and self.t[0] < t - self.window_s:
            self.t.popleft()
            self.T.popleft()

    def at(self, t: float, max_gap_s: float) -> np.ndarray | None:
        """The pose at time t, interpolated between the samples around it."""
        times = self.t
        k = bisect_left(times, t)
        if k < len(times) and times[k] == t:
            return self.T[k]
        if k == 0 or k == len(times) or times[k] - times[k - 1] > max_gap_s:
            return None
        s = (t - times[k - 1]) / (times[k] - times[k - 1])
        return interpolate_pose(self.T[k - 1], self.T[k], s)


class PeerIdentifier:
    """Names emitter tracks after the phones whose streams move the same way.

    Feed `add_phone(name, t, T_world_phone)` for each phone's streamed pose and
    `add_track(track, t, T_world_device)` for each pose the host estimates of a track's
    peer device in the observer's AR world (the two on one host clock, seconds);
    `identify(track)` then says which phone it is, or why it cannot tell yet.
    """

    def __init__(self, params: IdentityParams | None = None) -> None:
        self.params = params or IdentityParams()
        self._phones: dict[str, _History] = {}
        self._tracks: dict[object, _History] = {}
        self.rejected = 0  # poses refused (not finite, not a rotation)

    def add_phone(self, name: str, t: float, T_world_phone: np.ndarray) -> None:
        self._add(self._phones, name, t, T_world_phone)

    def add_track(self, track: object, t: float, T_world_device: np.ndarray) -> None:
        self._add(self._tracks, track, t, T_world_device)

    def forget_track(self, track: object) -> None:
        self._tracks.pop(track, None)

    def relabel_track(self, track: object, T_new: np.ndarray) -> None:
        """The track's poses are of another labelling of the same body (the roll twin,
        another phase: T_new = T_old D, D fixed in the body frame), and `T_new` (4x4) is
        its next pose in the new one: re-express its history in it, with D from the
        track's last pose (off by that frame's motion, a few mm), so its motions compare
        with the phones' again."""
        history = self._tracks.get(track)
        if history is None or not history.T or not _valid_pose(T_new):
            return
        D = np.linalg.inv(history.T[-1]) @ np.asarray(T_new, dtype=np.float64)
        if _valid_pose(D):
            history.T = deque(T @ D for T in history.T)

    def _add(self, table: dict, key: object, t: float, T: np.ndarray) -> None:
        if not math.isfinite(t) or not _valid_pose(T):
            self.rejected += 1
            return
        table.setdefault(key, _History(self.params.window_s)).add(float(t), T)

    def _motions(self, track: _History) -> list[tuple[float, np.ndarray, float, np.ndarray]]:
        """Disjoint consecutive track motions about step_s long: (t_i, T_i, t_j, T_j)."""
        out = []
        times = list(track.t)
        i = 0
        while i < len(times):
            j = bisect_left(times, times[i] + self.params.step_s, lo=i + 1)
            if j >= len(times):
                break
            out.append((times[i], track.T[i], times[j], track.T[j]))
            i = j
        return out

    def _cost(self, motions, phone: _History) -> tuple[float, int]:
        """Summed normalised cost of the motions this phone's stream covers."""
        p = self.params
        total, used = 0.0, 0
        for ti, Ti, tj, Tj in motions:
            Pi, Pj = phone.at(ti, p.max_gap_s), phone.at(tj, p.max_gap_s)
            if Pi is None or Pj is None:
                continue
            M_obs, M_p = _relative(Ti, Tj), _relative(Pi, Pj)
            rot = rotation_angle(M_obs[:3, :3].T @ M_p[:3, :3])
            length = float(np.linalg.norm(M_p[:3, 3]))
            sigma_t = p.sigma_trans_m + p.sigma_trans_share * length
            trans = float(np.linalg.norm(M_obs[:3, 3] - M_p[:3, 3]))
            total += min((rot / p.sigma_rot_rad) ** 2 + (trans / sigma_t) ** 2, p.max_motion_cost)
            used += 1
        return total, used

    def identify(self, track: object) -> Identity:
        p = self.params
        history = self._tracks.get(track)
        if history is None:
            return Identity(None, 0, math.nan, math.nan, "no poses of this track")
        motions = self._motions(history)
        scored = []
        for name, phone in self._phones.items():
            cost, used = self._cost(motions, phone)
            if used >= p.min_motions:
                scored.append((cost / used, cost, used, name))
        if not scored:
            return Identity(
                None, len(motions), math.nan, math.nan,
                f"fewer than {p.min_motions} motions overlap any phone's stream",
            )  # fmt: skip
        scored.sort()
        mean, cost, used, name = scored[0]
        if mean > p.max_mean_cost:
            return Identity(None, used, mean, math.nan, "no phone moves like this track")
        # Runners-up: every other phone, over the same number of motions (its mean,
        # scaled), and a body holding still (an unpaired phone, or no motion to go on).
        still = self._still_cost(motions, scored[0][3]) / used
        margin = still * used - cost
        for _, other_cost, other_used, _ in scored[1:]:
            margin = min(margin, other_cost / other_used * used - cost)
        if margin < p.min_margin:
            return Identity(
                None, used, mean, margin,
                "another phone, or a body holding still, explains it about as well: "
                "it needs more motion",
            )  # fmt: skip
        return Identity(name, used, mean, margin, "")

    def _still_cost(self, motions, covered_by: str) -> float:
        """Summed cost of the motions (those `covered_by`'s stream covers) under a body
        that does not move."""
        p = self.params
        phone = self._phones[covered_by]
        total = 0.0
        for ti, Ti, tj, Tj in motions:
            if phone.at(ti, p.max_gap_s) is None or phone.at(tj, p.max_gap_s) is None:
                continue
            M_obs = _relative(Ti, Tj)
            total += (rotation_angle(M_obs[:3, :3]) / p.sigma_rot_rad) ** 2
            total += (float(np.linalg.norm(M_obs[:3, 3])) / p.sigma_trans_m) ** 2
        return total
