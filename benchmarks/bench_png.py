"""Decoding time and size of a frame's colour and depth PNGs at zlib levels 0 and 1.

    python benchmarks/bench_png.py [--root DATASET_ROOT] [--frames 30]

Re-encodes the first frames of the root's training list (default: the real sample frame)
in memory at each level and times ``cv2.imdecode`` of the colour and depth images, one
thread: what `data.png_compression` trades (`conf/data/synth.yaml`).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import cv2

from symlit.data.ycb import frame_path, read_frame_list


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path(__file__).parents[1] / "../shared/ycb")
    parser.add_argument("--frames", type=int, default=30)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    lists = [args.root / "image_sets" / name for name in ("train.txt", "sample.txt")]
    frame_ids = read_frame_list(next(path for path in lists if path.is_file()))[: args.frames]
    images = [
        cv2.imread(str(frame_path(args.root, frame_id, suffix)), cv2.IMREAD_UNCHANGED)
        for frame_id in frame_ids
        for suffix in ("color.png", "depth.png")
    ]
    for level in (0, 1):
        encoded = [
            cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, level])[1] for image in images
        ]
        timings = []
        for start in range(0, len(encoded), 2):
            begin = time.perf_counter()
            for buffer in encoded[start : start + 2]:
                cv2.imdecode(buffer, cv2.IMREAD_UNCHANGED)
            timings.append(time.perf_counter() - begin)
        size = sum(len(buffer) for buffer in encoded) / len(frame_ids) / 2**20
        print(
            f"level {level}: colour + depth of a frame decode in median "
            f"{statistics.median(timings) * 1e3:.1f} ms, {size:.2f} MiB ({len(frame_ids)} frames)"
        )


if __name__ == "__main__":
    main()
