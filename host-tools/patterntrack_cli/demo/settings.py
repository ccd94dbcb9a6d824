"""The demo's settings: the scene, the schedule, pacing and the host's buffers."""

from __future__ import annotations

import numpy as np

SURFACE = "wood-table"
SUPERFRAME_HZ = 30.0  # each peer is seen this often
MAX_DEVICES = 8
MAX_SCHEDULE_SUPERFRAMES = 40
# Scene time tracked by default, s: two phones 6 s (360 frames to render); more phones
# 3 s, as eight phones make 1680 dot frames per second of scene (about 90 s of
# rendering per second of scene on two cores).
DEFAULT_SECONDS_TWO = 6.0
DEFAULT_SECONDS_MORE = 3.0
DEVICE_ID_BASE = 0x5054_0000_0000_0100  # module ids of the demo's devices
BENCH_MODULE_NICE = 10  # --bench: modules run below the host's priority
NAN3 = np.full(3, np.nan)  # a missing position (shared, never written)
NAN33 = np.full((3, 3), np.nan)  # a missing rotation
# Paced modules: seconds of frames their camera queue holds (32 buffers at 210 FPS,
# 9 MB of raw 640 x 360 frames on the Pi). It rides out the start-up burst, when eight
# modules and the host's first searches share this machine's two cores.
CAMERA_QUEUE_S = 0.15
HOST_RCVBUF_BYTES = 8 << 20  # the host's UDP receive buffer asked for
DATAGRAM_BYTES = 2304  # kernel memory a ~1 KB dot-frame datagram takes in that buffer
HOST_BACKLOG_S = 0.5  # s the host's receive thread may be held up without losing frames
STREAM_START_S = 0.3  # paced: the streams start this long after the last module is up
BENCH_STEADY_S = 3.0  # --bench: seconds measured once every module streams
DECODE_ALLOWANCE_S = 0.03  # CPU s per frame allowed for a module's decode-ahead
MIN_DOT_AREA_PX = 3  # free-running: smallest blob taken for a dot at the 1 ms exposure
FREE_RUNNING_HOST_NICE = 5  # free-running: the host runs this much below the modules
FREE_RUNNING_CAMERA_TIMEOUT_MS = 200  # a camera without frames this long is restarted
