"""The module processes: the real patterntrackd, one per phone, reading its capture
stream and sending dot frames to the host's UDP port."""

from __future__ import annotations

import math
from pathlib import Path

from .. import modules
from ..cli import CommandError
from .scene import device_name, module_id
from .settings import CAMERA_QUEUE_S, FREE_RUNNING_CAMERA_TIMEOUT_MS, MIN_DOT_AREA_PX


class ModuleProcesses:
    """Starts and checks the demo's patterntrackd processes; each gets a config file
    with its module id, pairing key and camera stream, and a log in `work`."""

    def __init__(self, firmware: Path, work: Path, keys: dict[int, bytes], host_port: int):
        self.firmware, self.work, self.keys, self.host_port = firmware, work, keys, host_port
        self.logs: dict[int, Path] = {}

    def _identity(self, i: int) -> dict:
        """Module i's id, pairing key file (written here) and replay counter file."""
        key_file = self.work / f"{device_name(i)}.key"
        key_file.write_text(self.keys[module_id(i)].hex())
        return {
            "module_id": module_id(i),
            "key_file": str(key_file),
            "counter_file": str(self.work / f"{device_name(i)}.counter"),
        }

    def config(self, i: int, folder: Path, fps: float, start_with_schedule: bool = False) -> Path:
        return modules.write_config(
            self.work / f"{device_name(i)}-{folder.name}.json",
            **self._identity(i),
            # sim: a camera stream at fps (0: as fast as the module takes frames)
            sim={"dir": str(folder), "fps": fps, "start_with_schedule": start_with_schedule},
            # The camera's frame queue: CAMERA_QUEUE_S of frames at this rate (a module
            # further behind loses frames), within what the firmware allows.
            camera={"buffers": min(32, max(4, math.ceil(fps * CAMERA_QUEUE_S)))},
            file={"fps": fps, "loop": False},
            status_period_ms=1000,
        )

    def config_free_running(self, i: int, folder: Path, camera: tuple) -> Path:
        """Config of a module on an emission scene: the passive lock on, for the
        camera `camera` (emission_scene.CAMERAS: preset, sensor, line us, sensor rows
        per stream row, shortest frame us)."""
        _preset, sensor, line_us, rows_per_row, min_frame_us = camera
        return modules.write_config(
            self.work / f"{device_name(i)}-{folder.name}.json",
            **self._identity(i),
            camera={
                "sensor": sensor,
                "width": 640,
                "height": 360,
                "exposure_us": 1000,
                "frame_duration_us": 33333,
                # six frame periods: a missed trigger costs this, then a new lock
                "timeout_ms": FREE_RUNNING_CAMERA_TIMEOUT_MS,
            },
            slot_clock={"mode": "off", "min_frame_us": min_frame_us},
            # A 1 ms exposure is nearly black: single-pixel quantisation steps of the
            # background pass the sigma threshold; a dot covers 5-20 pixels.
            detector={"min_area_px": MIN_DOT_AREA_PX},
            lock={
                "emitters": "free-running",
                "line_us": line_us,
                "sensor_rows_per_row": rows_per_row,
                "max_frame_us": 200000,
            },
            status_period_ms=1000,
        )

    def start_free_running(self, streams: dict[int, Path], camera: tuple) -> dict:
        """One process per device index in `streams` (its emission scene folder), the
        source ``emissions:DIR`` (its stream ends with the scene): {index: Popen}."""
        procs = {}
        for i, folder in streams.items():
            cfg = self.config_free_running(i, folder, camera)
            argv = [
                str(self.firmware),
                "--source",
                f"emissions:{folder}",
                "--link",
                f"udp://127.0.0.1:{self.host_port}",
                "--config",
                str(cfg),
            ]
            self.logs[i] = self.work / f"{device_name(i)}-{folder.name}.log"
            procs[i] = modules.spawn(argv, self.logs[i])
        return procs

    def check(self, procs: dict) -> None:
        """A module that exited with an error stops the demo with its log's last line."""
        for i, p in procs.items():
            if p.poll() not in (None, 0):
                log = self.logs.get(i)
                tail = log.read_text(errors="replace").strip().splitlines()[-1:] if log else []
                raise CommandError(
                    f"{device_name(i)}'s module (patterntrackd) exited with status "
                    f"{p.returncode}: {' '.join(tail) or 'no log'}"
                )

    def start(
        self,
        streams: dict[int, Path],
        fps: dict[int, float],
        live: bool,
        niceness: int = 0,
        once: bool = True,
        start_together: bool = False,
    ) -> dict:
        """One process per device index in `streams` (its capture folder): {index: Popen}.
        niceness > 0 runs the modules at that lower priority (`nice`); once=False
        loops a sim source over its frames until the module is stopped;
        start_together: paced sim sources wait for the slot schedule."""
        procs = {}
        for i, folder in streams.items():
            cfg = self.config(i, folder, fps[i], start_with_schedule=start_together)
            source = f"sim:{folder}" if live else f"file:{folder}"
            argv = ["nice", "-n", str(niceness)] if niceness > 0 else []
            argv += [
                str(self.firmware),
                "--source",
                source,
                "--link",
                f"udp://127.0.0.1:{self.host_port}",
                "--config",
                str(cfg),
            ] + (["--once"] if once else [])
            self.logs[i] = self.work / f"{device_name(i)}-{folder.name}.log"
            procs[i] = modules.spawn(argv, self.logs[i])
        return procs
