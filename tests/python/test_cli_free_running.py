"""The host path for modules locked on to free-running emitters: labelled dot frames
(wire version 2) reach the SDK Tracker with their timing label, keyed by emitter track;
mixed-band frames are split; unlabelled (version 1) frames are tracked as before; dot
logs and capture-folder runs keep the labels."""

from __future__ import annotations

import socket
import time

import numpy as np
import patterntrack as pt
import pytest
from fake_module import UdpFakeModule
from patterntrack import wire
from patterntrack_cli import cli
from patterntrack_cli.record import LogWriter
from patterntrack_cli.recordings import DotLog, _wire_frame
from patterntrack_cli.session import PoseLoop, frame_dots
from patterntrack_cli.track_common import peer_model
from test_cli_session import MID, collect_ws_messages, free_port, paired_module

needs_tracker = pytest.mark.skipif(not hasattr(pt, "Tracker"), reason="SDK Tracker not built")
RealTracker = getattr(pt, "Tracker", None)

PEER_ROWS = 200.0  # the peer's band: its dots above this row (px)
EMITTER, OTHER = 3, 7  # the module's emitter tracks of the peer and of another phone


@pytest.fixture(autouse=True)
def config_home(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))


def band(first: float, last: float, emitter: int, index: int, several: bool = False):
    b = wire.LockBand()
    b.first_row_px, b.last_row_px = first, last
    b.emitter, b.emission_index, b.several = emitter, index, several
    return b


def labelled_frame(seq: int, px, pts, junk: int = 40, several: bool = False) -> wire.DotFrame:
    """The peer's dots above PEER_ROWS as the caught emission of EMITTER (emission 4 seq,
    so the same phase every frame), and `junk` dots of another phone's band below them."""
    top = px[:, 1] < PEER_ROWS
    px, pts = px[top], pts[top]
    rng = np.random.default_rng(seq)
    jpx = np.column_stack([rng.uniform(20, 620, junk), np.linspace(230, 340, junk)])
    jpts = np.column_stack([rng.uniform(-0.5, 0.5, (junk, 2)), rng.uniform(0.5, 1.5, junk)])
    lab = wire.LockLabel()
    lab.emitter, lab.emission_index = EMITTER, 4 * seq
    lab.predicted_start_ns = 1_000_000 + seq
    lab.caught = lab.locked = True
    lab.bands = [
        band(px[:, 1].min(), px[:, 1].max(), EMITTER, 4 * seq, several),
        band(230.0, 340.0, OTHER, 11 + seq),
    ]
    return wire.make_dot_frame(
        MID, seq, np.vstack([px, jpx]), np.vstack([pts, jpts]), slot=1,
        exposure_start_ns=int(seq * 33_333_333), width_px=640, height_px=360, lock=lab,
    )  # fmt: skip


def peer_frame_data():
    mod = paired_module(free_port())
    mod.stop()
    return mod.frames[0], mod.truth


class SpyTracker:
    """A real Tracker that keeps what each update was given."""

    def __init__(self, model):
        self.inner = RealTracker(model)
        self.calls: list[tuple[int, tuple | None]] = []

    def update(self, points, t, timing=None):
        self.calls.append((len(points), timing))
        return self.inner.update(points, t, timing=timing)


def spy_loop(monkeypatch) -> PoseLoop:
    model, T_dp = peer_model("iphone-13-pro")
    monkeypatch.setattr(pt, "Tracker", SpyTracker)
    return PoseLoop(model, T_dp)


@needs_tracker
def test_labelled_frame_reaches_the_tracker_with_its_timing_and_one_band(monkeypatch):
    (px, pts), (R, t) = peer_frame_data()
    loop = spy_loop(monkeypatch)
    poses = []
    for seq in range(8):
        f = wire.decode(wire.encode(MID, labelled_frame(seq, px, pts))).payload
        poses += loop.update(frame_dots(f, f.exposure_start_ns * 1e-9))
    assert list(loop.trackers) == [(MID, "emitter", EMITTER)]  # not (module, slot)
    calls = loop.trackers[(MID, "emitter", EMITTER)].calls
    n_peer = int((px[:, 1] < PEER_ROWS).sum())
    assert calls == [(n_peer, (EMITTER, 4 * s)) for s in range(8)]
    assert loop.timed_frames == 8 and loop.split_frames == 8 and loop.dots_left_out == 8 * 40
    p = poses[-1]
    assert p is not None and p.peer == f"{MID:016x}/emitter{EMITTER}"
    assert (p.emitter_track, p.emission_index, p.dots_left_out) == (EMITTER, 28, 40)
    assert np.linalg.norm(p.T_ir_projector[:3, 3] - t) < 0.02
    assert "320 lifted dots left out" in loop.describe_split()


@needs_tracker
def test_caught_in_a_band_of_several_emissions_is_not_posed(monkeypatch):
    (px, pts), _ = peer_frame_data()
    loop = spy_loop(monkeypatch)
    f = labelled_frame(0, px, pts, several=True)
    assert loop.update(frame_dots(f, 0.0)) == []
    assert loop.trackers == {} and loop.misses == 1
    assert any("several" in why for why in loop.reasons)
    assert loop.split_frames == 0 and loop.describe_split() == ""


@needs_tracker
def test_unlabelled_frames_are_keyed_by_slot_without_timing(monkeypatch):
    (px, pts), _ = peer_frame_data()
    loop = spy_loop(monkeypatch)
    for seq in range(3):
        f = wire.make_dot_frame(MID, seq, px, pts, slot=2, exposure_start_ns=seq * 33_333_333)
        [p] = loop.update(frame_dots(f, f.exposure_start_ns * 1e-9))
    assert list(loop.trackers) == [(MID, "slot", 2)]
    assert loop.trackers[(MID, "slot", 2)].calls == [(len(px), None)] * 3
    assert p is not None and p.peer.endswith("/slot2") and p.emitter_track is None
    assert loop.describe_split() == ""
    from patterntrack_cli.pose_server import pose_message

    msg = pose_message(p.peer, p.module, 0.0, p.T[:3, :3], p.T[:3, 3], p.quality)
    assert "emitter_track" not in msg


def test_dot_log_keeps_the_labels(tmp_path):
    (px, pts), _ = peer_frame_data()
    sent = [labelled_frame(s, px, pts) for s in range(3)]
    sent.append(wire.make_dot_frame(MID, 3, px, pts, slot=1))  # one version 1 frame
    out = tmp_path / "l.ptlog"
    log = LogWriter(out)
    for f in sent:
        log.write(wire.encode(MID, f))
    log.finish(keep=True)
    back = list(DotLog(out))
    assert [d.raw for d in back] == [wire.encode(MID, f) for f in sent]
    for d, f in zip(back[:3], sent[:3]):
        assert (d.lock.emitter, d.lock.emission_index) == (f.lock.emitter, f.lock.emission_index)
        assert d.lock.caught and d.lock.locked
        assert [(b.emitter, b.emission_index) for b in d.lock.bands] == [
            (b.emitter, b.emission_index) for b in f.lock.bands
        ]
        assert d.bands.tolist() == f.dot_bands.tolist()  # every dot lifted here
    assert back[3].lock is None and (back[3].bands == -1).all()


@needs_tracker
def test_replay_of_a_labelled_dot_log_tracks_per_emitter(tmp_path, capsys):
    (px, pts), _ = peer_frame_data()
    out = tmp_path / "l.ptlog"
    log = LogWriter(out)
    for s in range(10):
        log.write(wire.encode(MID, labelled_frame(s, px, pts)))
    log.finish(keep=True)
    capsys.readouterr()
    assert cli.main(["replay", str(out), "--speed", "recorded", "--print-rate", "100"]) == 0
    text = capsys.readouterr().out
    assert "replayed 10 frames" in text and " 10 poses" in text
    assert f"{MID:016x}/emitter{EMITTER}" in text and "emission 36" in text
    assert "10 frames fed with the module's timing label" in text
    assert "400 lifted dots left out" in text
    assert cli.main(["replay", str(out), "--free-running"]) != 0
    assert "--free-running is for capture folders" in capsys.readouterr().err
    assert cli.main(["record", "-o", str(tmp_path / "x.ptlog"), "--free-running"]) != 0
    assert "--free-running is for --capture folders" in capsys.readouterr().err


def test_capture_jsonl_lock_object_becomes_the_wire_label():
    line = {
        "type": "dot_frame", "module_id": 7, "sequence": 4, "slot": 0,
        "exposure_start_ns": 123, "flags": 0, "width": 640, "height": 480,
        "dots": [{"u": 10.0, "v": 20.0, "point": None, "quality": 0},
                 {"u": 30.0, "v": 300.5, "point": None, "quality": 0}],
        "lock": {"emitter": 0, "emission_index": 0, "predicted_start_ns": 0, "caught": False,
                 "locked": False, "bands": [{"first_row": 20.0, "last_row": 20.0, "emitter": 2,
                                             "emission_index": 17, "several": False}]},
    }  # fmt: skip
    f = wire.decode(wire.encode(7, _wire_frame(line))).payload
    assert f.lock is not None and f.lock.emitter == 0 and not f.lock.caught
    assert [(b.first_row_px, b.emitter, b.emission_index) for b in f.lock.bands] == [(20.0, 2, 17)]
    assert f.dot_bands.tolist() == [0, -1]
    del line["lock"]
    assert wire.decode(wire.encode(7, _wire_frame(line))).payload.lock is None


class LabellingModule(UdpFakeModule):
    """The fake module sending the peer's frames labelled as a free-running module would."""

    def _dot_frame(self) -> bytes:
        px, pts = self.frames[0]
        f = labelled_frame(self.sent_frames, px, pts)
        f.exposure_start_ns = time.monotonic_ns()
        self.sent_frames += 1
        return wire.encode(self.module_id, f)


def labelling_module(port: int) -> LabellingModule:
    template = paired_module(port)
    template.stop()
    mod = LabellingModule(MID, port, key=template.key)
    mod.frames, mod.truth = template.frames, template.truth
    return mod.start()


def test_record_live_keeps_the_labels(tmp_path, capsys):
    port = free_port()
    mod = labelling_module(port)
    out = tmp_path / "live.ptlog"
    try:
        assert cli.main(["record", "-o", str(out), "--frames", "5", "--duration", "10"]) == 0
    finally:
        mod.stop()
    frames = list(DotLog(out))
    assert len(frames) == 5
    assert all(d.lock is not None and d.lock.emitter == EMITTER for d in frames)
    assert [d.lock.emission_index for d in frames] == [4 * d.sequence for d in frames]


@needs_tracker
def test_track_serves_the_emitter_track_and_emission_index(capsys):
    port, ws_port = free_port(), free_port(socket.SOCK_STREAM)
    mod = labelling_module(port)
    got: list = []

    th = collect_ws_messages(ws_port, got, 4)
    try:
        rc = cli.main(["track", "--no-phone", "--duration", "3", "--port", str(ws_port),
                       "--print-rate", "0"])  # fmt: skip
    finally:
        mod.stop()
        th.join(5)
    text = capsys.readouterr().out
    assert rc == 0
    poses = [m for m in got if m["type"] == "pose"]
    assert poses, got
    assert all(p["peer"] == f"{MID:016x}/emitter{EMITTER}" for p in poses)
    assert all(p["emitter_track"] == EMITTER and p["dots_left_out"] == 40 for p in poses)
    assert all(p["emission_index"] % 4 == 0 for p in poses)
    assert "free-running emitters (lock labels)" in text
    assert "frames fed with the module's timing label" in text


class OwnPhoneNames:
    """Stands in for PhoneNames: names EMITTER's track as the observer phone "alice"
    (the module's own emitter), every other track unknown."""

    def __init__(self, own_emitters=None) -> None:
        self.own_emitters = own_emitters

    def add_phone(self, *args) -> None:
        pass

    def name(self, pose, observer=None):
        assert observer == "alice"  # the observer named by --phone-name
        pose.phone = "alice" if pose.emitter_track == EMITTER else None
        return pose.phone


@needs_tracker
def test_track_sends_a_plan_that_leaves_out_the_modules_own_emitter(monkeypatch, capsys):
    monkeypatch.setattr("patterntrack_cli.track.PhoneNames", OwnPhoneNames)
    port = free_port()
    mod = labelling_module(port)
    try:
        rc = cli.main(["track", "--phone-name", "alice", "--phone-port", str(free_port()),
                       "--no-serve", "--duration", "3", "--print-rate", "0"])  # fmt: skip
    finally:
        mod.stop()
    text = capsys.readouterr().out
    assert rc == 0
    plans = [p for p in mod.applied if isinstance(p, wire.CapturePlan)]
    # Sent once: the own track's id did not change.
    assert [(p.mode, p.emitter_tracks) for p in plans] == [("all_except", [EMITTER])]
    assert f"capture plan: every emitter but tracks {EMITTER} (its own phone alice)" in text


def test_capture_folder_run_with_the_passive_lock_labels_frames(tmp_path, capsys):
    from test_cli_pair import native_daemon

    daemon = native_daemon()
    if daemon is None:
        pytest.skip("patterntrackd is not built")
    folder = tmp_path / "cap"
    assert cli.main(["simulate", "--out", str(folder), "--frames", "3"]) == 0
    out = tmp_path / "cap.ptlog"
    assert cli.main(["record", "--capture", str(folder), "-o", str(out), "--free-running",
                     "--daemon", str(daemon)]) == 0  # fmt: skip
    frames = list(DotLog(out))
    assert len(frames) == 3
    # Not steered: sweeping (emitter 0), yet every frame's bands are labelled.
    assert all(d.lock is not None and d.lock.emitter == 0 for d in frames)
    assert all(len(d.lock.bands) >= 1 and (d.bands >= 0).any() for d in frames)


def one_band_frame(seq: int, px, pts, emitter: int) -> wire.DotFrame:
    """All dots in one band, labelled as the caught emission of `emitter`: what a rolling
    shutter shows when two phones' pulses coincide (same rows, one band)."""
    lab = wire.LockLabel()
    lab.emitter, lab.emission_index = emitter, seq
    lab.caught = lab.locked = True
    lab.bands = [band(float(px[:, 1].min()), float(px[:, 1].max()), emitter, seq)]
    return wire.make_dot_frame(
        MID, seq, px, pts, slot=1, exposure_start_ns=int(seq * 33_333_333),
        width_px=640, height_px=360, lock=lab,
    )  # fmt: skip


@needs_tracker
def test_two_peers_in_one_exposure_are_split_between_their_tracks():
    from fake_module import peer_dots
    from patterntrack.rigid_motion import exp_rotation

    model, T_dp = peer_model("iphone-13-pro")
    loop = PoseLoop(model, T_dp)
    axis_a, axis_b = np.array([1, 0.2, 0]), np.array([0.2, 1, 0])
    truth = {
        EMITTER: (exp_rotation(0.3 * axis_a / np.linalg.norm(axis_a)), np.array([-0.3, 0.0, 0.0])),
        OTHER: (exp_rotation(-0.3 * axis_b / np.linalg.norm(axis_b)), np.array([0.35, 0.05, 0.1])),
    }
    dots = {e: peer_dots(R, t) for e, (R, t) in truth.items()}
    seq = 0
    for _ in range(6):  # each peer alone, frames interleaved: two tracks
        for e, (px, pts) in dots.items():
            f = wire.decode(wire.encode(MID, one_band_frame(seq, px, pts, e))).payload
            loop.update(frame_dots(f, seq / 30))
            seq += 1
    assert set(loop.last) == {(MID, "emitter", EMITTER), (MID, "emitter", OTHER)}
    assert loop.collision_frames == 0  # frames of one peer are not split
    mixed_px = np.vstack([dots[EMITTER][0], dots[OTHER][0]])
    mixed_pts = np.vstack([dots[EMITTER][1], dots[OTHER][1]])
    f = wire.decode(wire.encode(MID, one_band_frame(seq, mixed_px, mixed_pts, EMITTER))).payload
    poses = loop.update(frame_dots(f, seq / 30))
    assert loop.collision_frames == 1
    assert sorted(p.emitter_track for p in poses) == sorted([EMITTER, OTHER])
    for p in poses:
        R, t = truth[p.emitter_track]
        assert np.linalg.norm(p.T_ir_projector[:3, 3] - t) < 0.02
        assert p.dots_left_out == len(dots[EMITTER if p.emitter_track == OTHER else OTHER][0])
    caught = next(p for p in poses if p.emitter_track == EMITTER)
    assert caught.emission_index == seq  # the other track's pose has no emission index
    assert next(p for p in poses if p.emitter_track == OTHER).emission_index is None
    assert "1 frames held two tracked peers' patterns" in loop.describe_split()


@needs_tracker
def test_a_new_tracks_frame_is_not_split_with_another_tracks_prediction():
    # The other phone 15 cm beside the peer, turned alike: its predicted rays pass
    # within reach of a third of the peer's dots by chance. The peer's first frame (its
    # emitter's track has no prediction yet) must not pose the other track with them.
    from fake_module import peer_dots
    from patterntrack.rigid_motion import exp_rotation

    model, T_dp = peer_model("iphone-13-pro")
    loop = PoseLoop(model, T_dp)
    axis = np.array([1, 0.2, 0])
    R = exp_rotation(0.3 * axis / np.linalg.norm(axis))
    truth = {EMITTER: np.array([-0.3, 0.0, 0.0]), OTHER: np.array([-0.15, 0.02, 0.0])}
    dots = {e: peer_dots(R, t) for e, t in truth.items()}
    for seq in range(6):  # the other phone alone: its track
        f = wire.decode(wire.encode(MID, one_band_frame(seq, *dots[OTHER], OTHER))).payload
        loop.update(frame_dots(f, seq / 30))
    f = wire.decode(wire.encode(MID, one_band_frame(6, *dots[EMITTER], EMITTER))).payload
    poses = loop.update(frame_dots(f, 6 / 30))
    assert loop.collision_frames == 0
    assert [p.emitter_track for p in poses] == [EMITTER]
    assert poses[0].inliers == len(dots[EMITTER][1])
    assert np.linalg.norm(poses[0].T_ir_projector[:3, 3] - truth[EMITTER]) < 0.02
