"""Dot frames and the pose loop shared by `track`, `record` and `replay`.

Sources yield `Dots`: one module frame's dots with a timestamp.
  - `live_dots`: live modules on a link through the SDK's host path
    (`patterntrack.links.ModuleHost`: time sync, signed messages), clock-synced;
  - recorded sessions (dot logs, capture folders through the real `patterntrackd`):
    `recordings.py`, which also counts what a recording lost.

`PoseLoop` feeds each frame's lifted points to one `patterntrack.Tracker` per
(module, slot): a slot is one peer's emitter time slot. A module locked on to
free-running emitters labels its frames instead (wire version 2, `frame.lock`): its
slot means nothing, so its frames are keyed by emitter track, only the dots of one
emission are fed (`patterntrack.links.emission_dots`: the other bands' dots are left
out and counted) and a caught frame's (emitter track, emission index) goes to the
Tracker as its `timing`, which resolves the absolute phase (docs/phases.md). When two
tracked peers' pulses fall in one exposure, the frame's dots are split between their
tracks (`patterntrack.collision`) and each gets a pose. A pose estimate is the
peer projector's pose in the module's IR camera frame (T_ir_projector); the loop
turns it into the peer *device* pose (T_ir_device = T_ir_projector T_device_projector^-1)
and, when the phone's world pose and the pairing's T_phone_ir are known, into the
AR world: T_world_device = T_world_phone T_phone_ir T_ir_device.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from patterntrack import wire
from patterntrack.collision import split_between_tracks
from patterntrack.links.emission import emission_dots
from patterntrack.rigid_motion import interpolate_pose

from .module_link import module_hex

REPO = Path(__file__).resolve().parents[2]
PRIOR_MAX_AGE_S = 0.5  # a track's last pose predicts its dots for this long (s)
# Tracker sources of a pose that moved the track onto another labelling of the dots:
# the poses before it were of another orientation (docs/phases.md).
RELABELLING_SOURCES = ("twin", "phase")


class SessionError(Exception):
    pass


@dataclass
class Dots:
    module_id: int
    sequence: int
    slot: int
    t: float  # seconds: host clock when synced, else module clock
    points: np.ndarray  # (M, 3) lifted dots, metres, module IR camera frame
    n_dots: int  # all dots in the frame (lifted or not)
    flags: int
    pixels: np.ndarray | None = None  # (M, 2) centroids of the lifted dots, pixels
    raw: bytes = b""  # the wire message, when the source had one
    lock: wire.LockLabel | None = None  # the module's lock label (free-running emitters)
    bands: np.ndarray | None = None  # (M,) band of each lifted dot in lock.bands, -1 none


def frame_dots(frame, t: float, raw: bytes = b"") -> Dots:
    pts = np.asarray(frame.points, dtype=np.float64).reshape(-1, 3)
    px = np.asarray(frame.pixels, dtype=np.float64).reshape(-1, 2)
    q = np.asarray(frame.quality, dtype=np.int64).reshape(-1)
    lifted = (q & int(wire.DotQuality.LIFTED)) != 0
    bands = np.asarray(frame.dot_bands, dtype=np.int64).reshape(-1)[lifted]
    return Dots(
        int(frame.module_id), int(frame.sequence), int(frame.slot), t, pts[lifted],
        len(pts), int(frame.flags), px[lifted], raw, frame.lock, bands,
    )  # fmt: skip


# ----------------------------------------------------------------------------- sources


def find_native_daemon() -> Path:
    import platform

    from .image_builder import elf_machine

    want = {"x86_64": 62, "aarch64": 183, "armv7l": 40}.get(platform.machine())
    cands = [REPO / f"build/{c}/firmware/patterntrackd" for c in ("release", "check")]
    cands += sorted((REPO / "build").glob("*/firmware/patterntrackd"))
    for c in cands:
        try:
            with open(c, "rb") as f:
                if elf_machine(f.read(64)) == want:
                    return c
        except OSError:
            continue
    raise SessionError(
        "patterntrackd (built for this machine) not found under build/: run "
        "`scripts/build.sh release`, or pass --daemon PATH"
    )


def live_dots(host, timeout: float, sync_period_s: float = 1.0) -> Iterator[Dots]:
    """Dots of the live modules on one link (a ``patterntrack.links.ModuleHost``) that
    arrive within `timeout` s, timed on the host clock once a module is in sync (its
    arrival time until then); one time sync request per module and `sync_period_s`."""
    host.keep_in_sync(sync_period_s)
    for r in host.poll(timeout):
        yield frame_dots(r.payload, host.frame_time_s(r), wire.encode(r.module_id, r.payload))


# ----------------------------------------------------------------------------- poses


def se3(R, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=np.float64)
    T[:3, 3] = np.asarray(t, dtype=np.float64).ravel()
    return T


@dataclass
class PeerPose:
    peer: str
    module: str
    t: float
    T: np.ndarray  # 4x4 peer device pose in `frame`
    frame: str
    inliers: int
    rms: float
    quality: float
    T_ir_projector: np.ndarray  # 4x4, the estimator's answer
    emitter_track: int | None = None  # the module's emitter track (free-running), else None
    emission_index: int | None = None  # that emitter's emission the dots came from
    dots_left_out: int = 0  # lifted dots of the frame from other bands / emissions
    phone: str | None = None  # the paired phone this emitter track is, once told
    relabelled: bool = False  # the track just moved onto a relabelling (roll twin, phase)


@dataclass
class PoseLoop:
    """Trackers per (module, slot) or (module, emitter track) and the frame composition
    described above."""

    model: object  # patterntrack.PatternModel
    T_device_projector: np.ndarray  # peer device model, 4x4
    T_phone_ir: dict[int, np.ndarray] = field(default_factory=dict)  # per module, 4x4
    trackers: dict = field(default_factory=dict)
    frames: int = 0
    poses: int = 0
    misses: int = 0
    reasons: dict = field(default_factory=dict)
    split_frames: int = 0  # labelled frames fed with dots of other emissions left out
    dots_left_out: int = 0  # lifted dots those frames did not feed to a pose
    timed_frames: int = 0  # frames fed with the module's timing label
    collision_frames: int = 0  # frames whose dots were split between two or more tracks
    last: dict = field(default_factory=dict)  # key -> its last two (T_ir_projector, time s)

    def _tracker(self, key):
        import patterntrack as pt

        if key not in self.trackers:
            if not hasattr(pt, "Tracker"):
                raise SessionError(
                    "this build of the patterntrack SDK has no Tracker: rebuild it with "
                    "scripts/dev-install.sh"
                )
            self.trackers[key] = pt.Tracker(self.model)
        return self.trackers[key]

    def _miss(self, why: str) -> None:
        self.misses += 1
        self.reasons[why] = self.reasons.get(why, 0) + 1

    def update(self, dots: Dots, T_world_phone: np.ndarray | None = None) -> list[PeerPose]:
        """The poses one frame gives: one (its emission's peer), none, or one per track
        when another tracked peer's pattern shares the frame (a collision: each track
        gets the dots it explains, `patterntrack.collision`)."""
        self.frames += 1
        bands = dots.bands if dots.bands is not None else np.full(len(dots.points), -1)
        sel = emission_dots(dots.lock, bands)
        keep = sel.keep
        if sel.why and sel.emitter is not None and dots.lock is not None:
            # The caught pulse lies in a band of several: split it among the tracks.
            target = (sel.emitter, sel.emission_index)
            several = [
                i for i, b in enumerate(dots.lock.bands) if (b.emitter, b.emission_index) == target
            ]
            keep = np.isin(bands, several)
        elif sel.why:
            self._miss(sel.why)
            return []
        points = dots.points[keep]
        left_out = int(len(keep) - keep.sum())
        if sel.emitter is None:
            key = (dots.module_id, "slot", dots.slot)
        else:
            key = (dots.module_id, "emitter", sel.emitter)
        shares = {key: np.ones(len(points), bool)}
        priors = self._priors(dots.module_id, dots.t) if sel.emitter is not None else {}
        # Only a frame whose own emitter's track predicts its dots is split: a pattern no
        # track predicts loses a third of its dots to any other track's dense rays by
        # chance (patterntrack.collision), and they would pose that track wrongly.
        if len(points) and key in priors and any(k != key for k in priors):
            masks = split_between_tracks(points, priors, self.model, favoured=key)
            if any(k != key for k in masks):  # another tracked peer's dots are here
                self.collision_frames += 1
                claimed = np.any(list(masks.values()), axis=0)
                shares = {**masks, key: masks.get(key, ~claimed)}
        if sel.why and len(shares) == 1:
            self._miss(sel.why)
            return []
        if left_out:
            self.split_frames += 1
            self.dots_left_out += left_out
        if sel.timing is not None:
            self.timed_frames += 1
        poses = []
        for k, mask in shares.items():
            timing = sel.timing if k == key else None
            index = sel.emission_index if k == key else None
            pose = self._pose(k, points[mask], dots, timing, index, T_world_phone)
            if pose is not None:
                pose.dots_left_out = left_out + int(len(mask) - mask.sum())
                poses.append(pose)
        return poses

    def _priors(self, module_id: int, t: float) -> dict:
        """(R, t) at time t of this module's emitter tracks posed within PRIOR_MAX_AGE_S,
        at the constant velocity of their last two poses."""
        priors = {}
        for k, history in self.last.items():
            T1, t1 = history[-1]
            if k[0] != module_id or not 0 <= t - t1 <= PRIOR_MAX_AGE_S:
                continue
            T = T1
            if len(history) == 2 and 0 < t1 - history[0][1] <= PRIOR_MAX_AGE_S:
                T0, t0 = history[0]
                T = interpolate_pose(T0, T1, (t - t0) / (t1 - t0))
            priors[k] = (T[:3, :3], T[:3, 3])
        return priors

    def _pose(self, key, points, dots: Dots, timing, index, T_world_phone) -> PeerPose | None:
        if len(points) < 4:
            part = " in one emission" if len(points) < len(dots.points) else ""
            self._miss("fewer than 4 lifted dots" + part)
            return None
        est = self._tracker(key).update(points, dots.t, timing=timing)
        if not est.ok:
            self._miss(str(getattr(est, "reason", "no pose")))
            return None
        self.poses += 1
        self.last[key] = [*self.last.get(key, [])[-1:], (se3(est.R, est.t), dots.t)]
        T_ir_device = se3(est.R, est.t) @ np.linalg.inv(self.T_device_projector)
        frame = "module_ir"
        T = T_ir_device
        T_pi = self.T_phone_ir.get(dots.module_id)
        if T_world_phone is not None and T_pi is not None:
            T = T_world_phone @ T_pi @ T_ir_device
            frame = "phone_world"
        inl = int(getattr(est, "inliers", 0))
        rms = float(getattr(est, "rms", 0.0))
        amb = float(getattr(est, "ambiguity", 0.0))
        share = inl / max(1, len(points))
        quality = float(np.clip(share * (1.0 - 0.5 * np.clip(amb, 0, 1)), 0, 1))
        emitter = key[2] if key[1] == "emitter" else None
        peer = f"{key[1]}{key[2]}"
        return PeerPose(
            f"{module_hex(dots.module_id)}/{peer}", module_hex(dots.module_id), dots.t, T,
            frame, inl, rms, quality, se3(est.R, est.t), emitter, index,
            relabelled=str(getattr(est, "source", "")) in RELABELLING_SOURCES,
        )  # fmt: skip

    def describe_split(self) -> str:
        """What the band split left out, for a run's summary ("" when nothing)."""
        if not self.split_frames and not self.timed_frames:
            return ""
        return (
            f"  free-running emitters: {self.timed_frames} frames fed with the module's "
            f"timing label; {self.split_frames} frames held dots of other bands or "
            f"emissions, {self.dots_left_out} lifted dots left out of the poses; "
            f"{self.collision_frames} frames held two tracked peers' patterns, split "
            "between their tracks"
        )


OWN_EMITTER_TOL_M = 0.05  # a track posed this close to the module's own LiDAR is it
# A track is the own LiDAR once OWN_EMITTER_POSES of its poses sit there and none of
# its last OWN_EMITTER_WINDOW poses sat elsewhere: one frame holding both patterns may
# pose the own one on a peer's track, and a track that also poses elsewhere holds a
# peer (its pulses within the exposure of the own LiDAR's: one track to the lock).
OWN_EMITTER_POSES = 4
OWN_EMITTER_WINDOW = 30


def is_own_emitter(T_ir_projector: np.ndarray, T_ir_own_projector: np.ndarray) -> bool:
    """Whether a pose of an emitter track (4x4, module IR camera frame) is the module's
    own phone's LiDAR: that sits a few cm from the camera, rigidly (the pairing's
    T_phone_ir and the phone's T_device_projector), where no peer's can be. Only the
    position is judged: a track on the own pattern's roll twin or another phase is
    turned, not moved."""
    d = np.asarray(T_ir_projector, dtype=np.float64)[:3, 3] - T_ir_own_projector[:3, 3]
    return bool(np.isfinite(d).all() and np.linalg.norm(d) < OWN_EMITTER_TOL_M)


class PhoneNames:
    """Names a free-running module's emitter tracks after the phones they are
    (`patterntrack.peer_identity`): feed every phone's streamed pose with `add_phone`
    and let `name` label each world-frame pose; a track is re-judged at most every
    `every_s` seconds. A name is kept through stretches too still to tell apart and
    dropped once no phone moves like the track. A pose that moved its track onto a
    relabelling (`relabelled`: the roll twin, another phase) re-expresses the track's
    earlier poses in the new labelling (`PeerIdentifier.relabel_track`): they were of
    the same body, turned by a fixed body-frame transform.

    `own_emitters` (module hex -> T_ir_projector of its own phone's LiDAR, 4x4) names a
    module's own phone from a few poses: a track whose poses all sit where that LiDAR
    does (`is_own_emitter`; OWN_EMITTER_POSES of them, none elsewhere among its last
    OWN_EMITTER_WINDOW) is the observer, without waiting for motion; a track with a
    pose elsewhere is judged by motion."""

    def __init__(self, every_s: float = 0.5, own_emitters: dict | None = None) -> None:
        from patterntrack.peer_identity import PeerIdentifier

        self.identifier = PeerIdentifier()
        self.every_s = every_s
        self.own_emitters = dict(own_emitters or {})
        self._at_own: dict[str, deque] = {}  # track -> its last poses: at the own LiDAR?
        self._judged: dict[str, tuple[float, str | None]] = {}
        self._lock = threading.Lock()  # phone poses arrive on the stream's thread

    def add_phone(self, name: str, t: float, T_world_phone: np.ndarray) -> None:
        with self._lock:
            self.identifier.add_phone(name, t, T_world_phone)

    def name(self, pose: PeerPose, observer: str | None = None) -> str | None:
        """The phone `pose`'s emitter track is (also set as `pose.phone`), or None while
        it cannot tell; `observer`: the name of the phone whose module saw it."""
        own = self.own_emitters.get(pose.module)
        if observer is not None and own is not None and pose.emitter_track is not None:
            at_own = self._at_own.setdefault(pose.peer, deque(maxlen=OWN_EMITTER_WINDOW))
            at_own.append(is_own_emitter(pose.T_ir_projector, own))
            if len(at_own) >= OWN_EMITTER_POSES and all(at_own):
                self._judged[pose.peer] = (pose.t, observer)
                pose.phone = observer
                return observer
            if self._judged.get(pose.peer, (0.0, None))[1] == observer and not at_own[-1]:
                self._judged.pop(pose.peer)  # it poses elsewhere too: motion decides
        if pose.frame != "phone_world" or pose.emitter_track is None:
            return None  # only world poses of emitter tracks can be compared
        with self._lock:
            if pose.relabelled:  # its earlier poses were of the old labelling
                self.identifier.relabel_track(pose.peer, pose.T)
            self.identifier.add_track(pose.peer, pose.t, pose.T)
        last_t, phone = self._judged.get(pose.peer, (-math.inf, None))
        if pose.t - last_t >= self.every_s:
            with self._lock:
                answer = self.identifier.identify(pose.peer)
            if answer.phone is not None:
                phone = answer.phone
            elif answer.mean_cost > self.identifier.params.max_mean_cost:
                phone = None  # no phone moves like this track (NaN: not judged, kept)
            self._judged[pose.peer] = (pose.t, phone)
        pose.phone = phone
        return phone
