"""The WebSocket pose server (with a real WebSocket client) and the phone data stream
(real UDP sockets, simulated phone)."""

from __future__ import annotations

import json
import os
import shutil
import socket
import ssl
import subprocess
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from patterntrack_cli import phone_stream as ps
from patterntrack_cli.pose_server import PoseServer, pose_message, quaternion_xyzw, tls_context
from websockets.exceptions import InvalidMessage, InvalidStatus
from websockets.sync.client import connect


def _rot(rx, ry, rz):
    R, _ = cv2.Rodrigues(np.array([rx, ry, rz], float))
    return R


@pytest.mark.parametrize("rv", [(0, 0, 0), (0.3, -0.2, 0.1), (np.pi, 0, 0), (0, 3.1, 0.2)])
def test_quaternion_matches_rotation(rv):
    R = _rot(*rv)
    x, y, z, w = quaternion_xyzw(R)
    Rq = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    assert np.allclose(Rq, R, atol=1e-9) and w >= 0


def test_websocket_clients_get_hello_latest_and_live_poses():
    with PoseServer(port=0) as server:
        R = _rot(0.1, 0.2, 0.3)
        server.publish(pose_message("iphone#1", "pt-1", 100.5, R, [0.1, -0.2, 1.5], 0.9, 88, 0.002))
        with connect(server.url, open_timeout=5) as ws:
            hello = json.loads(ws.recv(timeout=5))
            assert hello["type"] == "hello" and hello["axes"] == "x right, y down, z forward"
            first = json.loads(ws.recv(timeout=5))  # latest pose of the known peer
            assert first["peer"] == "iphone#1" and first["position"] == [0.1, -0.2, 1.5]
            assert np.allclose(first["quaternion"], quaternion_xyzw(R), atol=1e-6)
            deadline = time.monotonic() + 5
            while server.clients == 0 and time.monotonic() < deadline:
                time.sleep(0.01)
            server.publish(pose_message("iphone#2", "pt-1", 101.0, np.eye(3), [0, 0, 2], 1.5))
            live = json.loads(ws.recv(timeout=5))
            assert live["peer"] == "iphone#2" and live["quality"] == 1.0  # clipped to 0..1
            assert live["quaternion"] == [0.0, 0.0, 0.0, 1.0]
            ws.send("not json")
            ws.send(json.dumps({"type": "ping"}))
            assert json.loads(ws.recv(timeout=5)) == {"type": "pong"}


def test_port_in_use_is_reported():
    with PoseServer(port=0) as a:
        with pytest.raises(OSError):
            PoseServer(port=a.port).start()


def test_phone_stream_receives_simulated_phone_and_moves_the_plane():
    stream = ps.PhoneStream("127.0.0.1", 0)
    R_wp = _rot(0.0, 0.5, 0.0)
    phone = ps.SimulatedPhone(
        "127.0.0.1", stream.port, R_world_phone=R_wp, t_world_phone=np.array([1.0, 0, 0]),
        plane=(np.array([0.0, 0.0, 1.0]), 0.6),
    )  # fmt: skip
    try:
        state = stream.wait(5)
        assert state is not None and state.phone == "iphone-13-pro"
        assert np.allclose(state.R_world_phone, R_wp)
        # IR camera 3 cm to the right of the phone camera, same orientation:
        n, d = state.plane_in(np.eye(3), np.array([0.03, 0.0, 0.0]))
        assert np.allclose(n, [0, 0, 1]) and d == pytest.approx(0.6)
        # ... tilted by 10 degrees about x and 2 cm lower (y down):
        R_pi = _rot(np.radians(10), 0, 0)
        n, d = state.plane_in(R_pi, np.array([0.0, 0.02, 0.0]))
        p_phone = np.array([0.1, 0.05, 0.6])  # a point on the plane, phone frame
        p_ir = R_pi.T @ (p_phone - np.array([0.0, 0.02, 0.0]))
        assert n @ p_ir == pytest.approx(d)
    finally:
        phone.close()
        stream.close()


def test_phone_stream_counts_and_ignores_bad_datagrams():
    stream = ps.PhoneStream("127.0.0.1", 0)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        bad = [b"\xff\xfe", b"[]", json.dumps({"type": "phone", "version": 9}).encode(),
               ps.phone_message("x", np.eye(3) * 2, np.zeros(3), None)]  # fmt: skip
        for b in bad:
            tx.sendto(b, ("127.0.0.1", stream.port))
        deadline = time.monotonic() + 5
        while stream.rejected < len(bad) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert stream.rejected == len(bad) and stream.latest is None
        assert "not a rotation" in stream.last_error
    finally:
        tx.close()
        stream.close()


def test_depth_grid_gives_the_plane():
    n_true = np.array([0.0, -0.3, 1.0])
    n_true /= np.linalg.norm(n_true)
    d_true = 0.7
    cols, rows, f = 16, 12, 14.0
    v, u = np.mgrid[0:rows, 0:cols]
    rays = np.stack([(u - 7.5) / f, (v - 5.5) / f, np.ones_like(u, float)], axis=-1)
    z = d_true / (rays @ n_true)
    depth = {"cols": cols, "rows": rows, "fx": f, "fy": f, "cx": 7.5, "cy": 5.5,
             "z": z.ravel().tolist()}  # fmt: skip
    n, d = ps.fit_plane(depth)
    assert np.allclose(n, n_true, atol=1e-9) and d == pytest.approx(d_true)
    with pytest.raises(ps.PhoneStreamError):
        ps.fit_plane({**depth, "z": [0.0] * (cols * rows)})


def test_phone_port_in_use():
    a = ps.PhoneStream("127.0.0.1", 0)
    try:
        with pytest.raises(ps.PhoneStreamError, match="--phone-port"):
            ps.PhoneStream("127.0.0.1", a.port)
    finally:
        a.close()


EXAMPLES = Path(__file__).resolve().parents[2] / "host-tools" / "examples"


def lan_address() -> str | None:
    """An address of this machine that is not loopback (clients from it are 'remote')."""
    for probe in ("10.255.255.255", "192.0.2.1", "203.0.113.1"):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.connect((probe, 9))  # no datagram is sent: this only picks a route
            addr = s.getsockname()[0]
        except OSError:
            continue
        finally:
            s.close()
        if not addr.startswith("127."):
            return addr
    return None


def self_signed(tmp: Path, ips: list[str]) -> tuple[Path, Path]:
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    cert, key = tmp / "cert.pem", tmp / "key.pem"
    san = ",".join(f"IP:{ip}" for ip in ips)
    subprocess.run(["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt",
                    "ec_paramgen_curve:prime256v1", "-nodes", "-days", "2", "-subj",
                    "/CN=patterntrack test", "-addext", f"subjectAltName={san}",
                    "-keyout", str(key), "-out", str(cert)], check=True,
                   capture_output=True)  # fmt: skip
    return cert, key


def test_poses_name_their_frame_and_the_hello_follows_them():
    with PoseServer(port=0) as server:
        with connect(server.url, open_timeout=5) as ws:
            hello = json.loads(ws.recv(timeout=5))
            assert hello["frame"] == "module_ir" and hello["version"] == 2
            server.publish(pose_message("p", "m", 1.0, np.eye(3), [0, 0, 1], 0.5))
            server.publish(pose_message("p", "m", 2.0, np.eye(3), [0, 0, 1], 0.5,
                                        frame="phone_world"))  # fmt: skip
            frames = [json.loads(ws.recv(timeout=5))["frame"] for _ in range(2)]
        assert frames == ["module_ir", "phone_world"]
        with connect(server.url, open_timeout=5) as ws:
            assert json.loads(ws.recv(timeout=5))["frame"] == "phone_world"
            assert json.loads(ws.recv(timeout=5))["frame"] == "phone_world"  # latest pose


def test_lan_clients_need_tls_and_an_app_token(tmp_path):
    lan = lan_address()
    if lan is None:
        pytest.skip("this machine has no non-loopback IPv4 address")
    cert, key = self_signed(tmp_path, ["127.0.0.1", lan])
    ctx = ssl.create_default_context(cafile=str(cert))
    with PoseServer("0.0.0.0", 0, tls_context(cert, key), {"app-token-1"}) as server:
        # From this machine (loopback): no token needed, but TLS.
        with connect(f"wss://127.0.0.1:{server.port}", ssl=ctx, open_timeout=5) as ws:
            assert json.loads(ws.recv(timeout=5))["type"] == "hello"
        # From the LAN address: refused without the token or with a wrong one...
        for path in ("/", "/?token=wrong"):
            with pytest.raises(InvalidStatus) as e:
                connect(f"wss://{lan}:{server.port}{path}", ssl=ctx, open_timeout=20)
            assert e.value.response.status_code == 401
        # ...let in with it (query or bearer header).
        with connect(f"wss://{lan}:{server.port}/?token=app-token-1", ssl=ctx,
                     open_timeout=5) as ws:  # fmt: skip
            assert json.loads(ws.recv(timeout=5))["type"] == "hello"
        with connect(f"wss://{lan}:{server.port}/", ssl=ctx, open_timeout=5,
                     additional_headers={"Authorization": "Bearer app-token-1"}) as ws:  # fmt: skip
            assert json.loads(ws.recv(timeout=5))["type"] == "hello"
        assert server.refused == 2
        # Plain ws:// to a TLS server fails.
        with pytest.raises((OSError, InvalidMessage, TimeoutError)):
            connect(f"ws://127.0.0.1:{server.port}", open_timeout=3)


def test_track_refuses_a_lan_bind_without_tls(tmp_path, monkeypatch, capsys):
    from patterntrack_cli import cli, pairing_store

    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))
    pairing_store.save({"module_id": "00000000c0ffee01", "link": "udp://127.0.0.1:1",
                        "key": "00" * 32, "app_token": "t"})  # fmt: skip
    assert cli.main(["track", "--host", "0.0.0.0", "--no-phone", "--duration", "0.1"]) == 2
    assert "--tls-cert" in capsys.readouterr().err
    assert cli.main(["track", "--host", "0.0.0.0", "--tls-cert", "c.pem", "--no-phone"]) == 2
    assert "both --tls-cert and --tls-key" in capsys.readouterr().err
    assert cli.main(["track", "--host", "0.0.0.0", "--tls-cert", str(tmp_path / "no.pem"),
                     "--tls-key", str(tmp_path / "no.pem"), "--no-phone"]) == 1  # fmt: skip
    assert "no such file" in capsys.readouterr().err


def test_node_example_client_runs_on_plain_node_over_wss_with_a_token(tmp_path):
    node = shutil.which("node")
    if node is None:
        pytest.skip("Node.js is not installed")
    lan = lan_address()
    host = lan or "127.0.0.1"
    cert, key = self_signed(tmp_path, ["127.0.0.1", host])
    env = dict(os.environ, NODE_EXTRA_CA_CERTS=str(cert))
    with PoseServer("0.0.0.0", 0, tls_context(cert, key), {"tok"}) as server:
        url = f"wss://{host}:{server.port}/?token=tok"
        # `node pose_client.mjs` as the README says: on Node 20 it restarts itself with
        # --experimental-websocket.
        proc = subprocess.Popen([node, str(EXAMPLES / "pose_client.mjs"), url, "--poses", "2"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=env)  # fmt: skip
        try:
            deadline = time.monotonic() + 20
            while server.clients == 0 and time.monotonic() < deadline and proc.poll() is None:
                time.sleep(0.05)
            assert server.clients == 1, proc.stderr.read() if proc.poll() is not None else ""
            server.publish(pose_message("peer-7", "pt-1", 5.0, np.eye(3), [0.1, 0.2, 0.3], 0.8))
            server.publish(pose_message("peer-7", "pt-1", 5.1, np.eye(3), [0.1, 0.2, 0.4], 0.8,
                                        frame="phone_world"))  # fmt: skip
            out, err = proc.communicate(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 0, err
    lines = out.splitlines()
    assert lines[0].startswith("peer-7 [module_ir]") and "p=(0.100, 0.200, 0.300)" in lines[0]
    assert lines[1].startswith("peer-7 [phone_world]")


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


def test_pose_page_in_headless_chromium(tmp_path):
    chromium = _chromium()
    if chromium is None:
        pytest.skip("chromium is not installed (Debian package chromium, scripts/deps/apt.txt)")
    with PoseServer("127.0.0.1", 0) as server:
        stop = threading.Event()

        def feed():  # a peer's poses, until the page has been read
            peer, i = "00000000c0ffee01/slot1", 0
            while not stop.is_set():
                msg = pose_message(peer, peer[:16], float(i), np.eye(3), [0.25, -0.5, 1.5], 0.9)
                server.publish(msg)
                i += 1
                time.sleep(0.1)

        th = threading.Thread(target=feed, daemon=True)
        th.start()
        try:
            p = subprocess.run(
                [chromium, "--headless", "--no-sandbox", "--disable-gpu",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
                 "--virtual-time-budget=5000", "--dump-dom", f"http://127.0.0.1:{server.port}/"],
                capture_output=True, text=True, timeout=120,
            )  # fmt: skip
        finally:
            stop.set()
            th.join(5)
    dom = p.stdout
    assert "PatternTrack peer poses" in dom, p.stderr[-2000:]
    # The page converted the pose to WebXR axes (y and z flipped) and named its frame.
    assert 'data-peer="00000000c0ffee01/slot1"' in dom, dom[-2000:]
    assert "<td>module_ir</td>" in dom and "0.250, 0.500, -1.500" in dom


def test_phone_stream_keeps_the_observer_apart_from_other_phones():
    stream = ps.PhoneStream("127.0.0.1", 0, observer="bob")
    heard = []
    stream.on_state = heard.append
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for name in ("alice", "bob", "carol"):
            tx.sendto(ps.phone_message("iphone-13-pro", np.eye(3), np.zeros(3), None,
                                       name=name), ("127.0.0.1", stream.port))  # fmt: skip
        bad = ps.phone_message("iphone-13-pro", np.eye(3), np.zeros(3), None, name="")
        tx.sendto(bad, ("127.0.0.1", stream.port))
        deadline = time.monotonic() + 5
        while len(heard) + stream.rejected < 4 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert stream.latest is not None and stream.latest.name == "bob"
        assert [s.name for s in heard] == ["alice", "bob", "carol"]
        assert stream.names == {"alice", "bob", "carol"} and stream.rejected == 1
        assert "name must be" in stream.last_error
    finally:
        tx.close()
        stream.close()


def test_a_message_without_a_name_is_named_after_its_device_model():
    state = ps.parse(ps.phone_message("iphone-15-pro", np.eye(3), np.zeros(3), None))
    assert state.name == "iphone-15-pro" and state.phone == "iphone-15-pro"
