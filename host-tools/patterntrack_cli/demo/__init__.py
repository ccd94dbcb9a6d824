"""`patterntrack demo`: the end-to-end path on the built-in simulator.

A table scene with N hand-held phones (default 2), each with its clip-on module.
Every module is the real firmware binary (patterntrackd) reading its simulated
capture stream (the IR frames its camera would take, with its phone's depth map
and plane for lifting) and sending dot frames over a real UDP socket on loopback.
The host decodes them (wire protocol), keeps each module's clock in sync (time
sync exchanges), tracks every peer each module sees and compares with the
simulator's truth.

Free-running phones (the default, `--emitters free-running`): every phone fires its
LiDAR on its own clock, each module's passive lock steers its camera on to the
peers' pulses and labels its frames with emitter track and emission index; the host
poses each labelled emission, splits frames two peers share, and names each emitter
track after the phone whose own AR stream moves the same way (free_running).

Controlled slots (`--emitters controlled-slots`, for a phone whose emitter could be
timed; no real one can):
1. Slot schedule (patterntrack.slots). The phones cold-start in random slots of a
   superframe of N slots (30 superframes per second). Each superframe every module
   looks in every occupied slot; the simulator renders what its camera sees there
   (both patterns when two phones share the slot); the firmware finds the dots and
   the host's collision detector classifies each capture. Colliding phones back off
   at random; the host sends every new schedule in the authenticated slot-schedule
   message. Repeats until one superframe is clean.
2. Tracking. With the clean schedule each module captures every peer's slot for
   --seconds of scene time, paced in real time.

Both show a live terminal view (progress, per-peer pose and error, frame rate and
latency: module exposure timestamp to pose available on the host, converted with
time sync), then a summary on the terminal and a plot (out/demo/demo.png):
estimated against true trajectories and the error over time.

`--bench` (controlled slots) runs the modules unpaced, looping over the same frames
for BENCH_STEADY_S seconds once all of them stream, and reports the pipeline's
sustained rate per peer, the CPU per frame and the latency distribution.

The package, one module per part, each directing SDK objects:
  settings   the run's constants (scene, schedule, pacing, buffers)
  scene      phones around a table, the captures of each superframe, rendering
  processes  the patterntrackd module processes and their config files
  host       the host's end: patterntrack.links.ModuleHost over a UDP socket
  receive    the host's receive loop of a tracking run (both emitter models)
  pairs      what each module's tracker made of each peer
  cpu        CPU time per dot frame of the modules and the host
  view       the live terminal view
  phases     the schedule and tracking phases (controlled slots)
  emission_scene  free-running phones: the emission scene folders of the modules
  phone_apps      free-running phones: each phone's AR stream to the host
  free_running    free-running phones: the modules' passive locks and the host's tracks
  summary    the summary's figures; plot: out/demo/demo.png
  command    `patterntrack demo` itself
"""

from .command import register, run
from .cpu import CpuMeter, process_cpu_s
from .host import Host
from .pairs import PairTrack, dots_of, lifted_points
from .phases import Demo
from .scene import (
    CaptureSpec,
    SlotScene,
    device_name,
    module_id,
    projector_pose,
    render_all,
    render_stream,
    superframe_captures,
    viewer_pose,
)
from .settings import *  # noqa: F403  (the run's settings, e.g. demo.BENCH_STEADY_S)
from .summary import bench_figures, lost_in, streaming_window, summarize

__all__ = [
    "CaptureSpec",
    "CpuMeter",
    "Demo",
    "Host",
    "PairTrack",
    "SlotScene",
    "bench_figures",
    "device_name",
    "dots_of",
    "lifted_points",
    "lost_in",
    "module_id",
    "process_cpu_s",
    "projector_pose",
    "register",
    "render_all",
    "render_stream",
    "run",
    "streaming_window",
    "summarize",
    "superframe_captures",
    "viewer_pose",
]
