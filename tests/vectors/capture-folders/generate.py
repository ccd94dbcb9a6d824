"""Writes the shared capture-folder cases: <case>/camera.json, <case>/frames/...
and <case>/expected.json, the verdict both readers (firmware/src/sources/
capture_folder.cpp and sdk/python/patterntrack/capture.py) must give under the rule
of docs/capture-folder.md.

expected.json: {"about": what the case is,
                "open": "ok" | {"error": text the message contains},
                "frames": [[index, "ok" | {"error": text}], ...] (when it opens)}
The folders are committed; rerun this only when the rule changes:
    .venv/bin/python tests/vectors/capture-folders/generate.py
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np

OUT = Path(__file__).resolve().parent
W, H = 16, 12
CAMERA = {"width": W, "height": H, "fx": 20.0, "fy": 20.0, "cx": 7.5, "cy": 5.5,
          "model": "pinhole", "dist": []}  # fmt: skip
PLANE = {"n": [0.0, -0.6, -0.8], "d": -0.9}
META = {"index": 0, "timestamp_s": 1.5, "exposure_s": 0.002, "row_time_s": 2e-5}


def frame(value: int = 40, dtype=np.uint8, shape=(H, W)) -> np.ndarray:
    img = np.full(shape, value, dtype)
    img[H // 2 - 1 : H // 2 + 1, W // 2 - 1 : W // 2 + 1] = 200 if dtype == np.uint8 else 50000
    return img


class Case:
    def __init__(self, name: str, about: str) -> None:
        self.dir = OUT / name
        shutil.rmtree(self.dir, ignore_errors=True)
        (self.dir / "frames").mkdir(parents=True)
        (self.dir / "camera.json").write_text(json.dumps(CAMERA, indent=1) + "\n")
        self.expected: dict = {"about": about, "open": "ok", "frames": []}

    def path(self, name: str) -> Path:
        return self.dir / "frames" / name

    def png(self, name: str, img: np.ndarray) -> None:
        assert cv2.imwrite(str(self.path(name)), img)

    def text(self, name: str, text: str) -> None:
        self.path(name).write_text(text)

    def good(self, index: int, **extra) -> None:
        self.png(f"{index:06d}.png", frame(40 + index % 100))
        if extra.get("depth"):
            self.png(f"{index:06d}.depth.png", np.full((H, W), 1200, np.uint16))
        if extra.get("plane"):
            self.text(f"{index:06d}.plane.json", json.dumps(PLANE))
        if extra.get("meta"):
            self.text(f"{index:06d}.json", json.dumps({**META, "index": index}))

    def verdict(self, index: int, error: str | None = None) -> None:
        self.expected["frames"].append([index, "ok" if error is None else {"error": error}])

    def refused(self, error: str) -> None:
        self.expected = {"about": self.expected["about"], "open": {"error": error}}

    def write(self) -> None:
        (self.dir / "expected.json").write_text(json.dumps(self.expected, indent=1) + "\n")


def main() -> None:
    c = Case("valid", "8- and 16-bit frames with depth, plane and metadata; gaps in indices")
    c.good(0, depth=True, plane=True, meta=True)
    c.png("000001.png", frame(1000, np.uint16))
    c.good(7, meta=True)
    c.png("1234567.png", frame(60))  # a 7-digit index needs no padding
    c.text(".DS_Store", "hidden files are ignored")
    for i in (0, 1, 7, 1234567):
        c.verdict(i)
    c.write()

    c = Case("stray-entry", "a file that is not a frame file in frames/")
    c.good(0)
    c.text("notes.txt", "x")
    c.refused("unexpected entry")
    c.write()

    c = Case("subfolder", "a folder inside frames/")
    c.good(0)
    c.path("000001.png").mkdir()
    (c.path("000001.png") / ".keep").write_text("")  # git keeps no empty folder
    c.refused("unexpected entry")
    c.write()

    c = Case("seven-digit-padded", "an index padded beyond 6 digits (0000001.png)")
    c.good(0)
    c.png("0000001.png", frame())
    c.refused("unexpected entry")
    c.write()

    c = Case("short-index", "an index with fewer than 6 digits (1.png)")
    c.good(0)
    c.png("1.png", frame())
    c.refused("unexpected entry")
    c.write()

    c = Case("no-frames", "frames/ holds nothing but hidden files")
    c.text(".keep", "")
    c.refused("no NNNNNN.png frames")
    c.write()

    c = Case("no-camera", "camera.json missing")
    c.good(0)
    (c.dir / "camera.json").unlink()
    c.refused("camera.json")
    c.write()

    c = Case("orphan-depth", "a depth map without its frame image: that frame is bad")
    c.good(0)
    c.png("000001.depth.png", np.full((H, W), 1200, np.uint16))
    c.good(2)
    c.verdict(0)
    c.verdict(1, "missing")
    c.verdict(2)
    c.write()

    c = Case("non-unit-normal", "plane normal of length 2")
    c.good(0)
    c.text("000000.plane.json", json.dumps({"n": [0, 0, -2], "d": -3}))
    c.good(1, plane=True)
    c.verdict(0, "must be a unit vector")
    c.verdict(1)
    c.write()

    c = Case("zero-normal", "plane normal of length 0")
    c.good(0)
    c.text("000000.plane.json", json.dumps({"n": [0, 0, 0], "d": 1}))
    c.verdict(0, "must be a unit vector")
    c.write()

    c = Case("depth-other-size", "a depth map of half the frame's size")
    c.good(0)
    c.png("000000.depth.png", np.full((H // 2, W // 2), 1200, np.uint16))
    c.verdict(0, "is not the IR frame's")
    c.write()

    c = Case("depth-8-bit", "an 8-bit depth map")
    c.good(0)
    c.png("000000.depth.png", np.full((H, W), 12, np.uint8))
    c.verdict(0, "depth must be 16-bit greyscale")
    c.write()

    c = Case("frame-other-size", "a frame of another size than camera.json")
    c.png("000000.png", frame(shape=(H, W + 2)))
    c.good(1)
    c.verdict(0, "differs from camera.json")
    c.verdict(1)
    c.write()

    c = Case("colour-frame", "a 3-channel frame")
    c.png("000000.png", np.dstack([frame()] * 3))
    c.verdict(0, "not a greyscale PNG without alpha")
    c.write()

    c = Case("truncated-frame", "a frame PNG cut short")
    c.good(0)
    c.good(1)
    data = c.path("000001.png").read_bytes()
    c.path("000001.png").write_bytes(data[: len(data) // 2])
    c.verdict(0)
    c.verdict(1, "corrupt or truncated PNG")
    c.write()

    c = Case("not-png", "a frame file that is not a PNG")
    c.text("000000.png", "GIF89a")
    c.verdict(0, "not a PNG file")
    c.write()

    bad_meta = [
        ('{"timestamp_s": "soon"}', "'timestamp_s' must be a finite number"),
        ('{"exposure_s": -0.5}', "'exposure_s' out of range"),
        ('{"row_time_s": 2}', "'row_time_s' out of range"),
        ('{"timestamp_s": true}', "'timestamp_s' must be a finite number"),
        ('{"index": 9}', "'index' is 9"),
        ("[1, 2]", "frame metadata must be a JSON object"),
        ('{"timestamp_s": ', "not valid JSON"),
    ]
    c = Case("bad-metadata", "metadata with wrong types, ranges or index, one per frame")
    for i, (text, error) in enumerate(bad_meta):
        c.good(i)
        c.text(f"{i:06d}.json", text)
        c.verdict(i, error)
    c.good(len(bad_meta), meta=True)
    c.verdict(len(bad_meta))
    c.write()


if __name__ == "__main__":
    main()
