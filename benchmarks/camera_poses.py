"""Where the camera stands in real frames and in renders: distance and elevation.

    python benchmarks/camera_poses.py [--root ../shared/ycb --list image_sets/real_val.txt] \
        [--synth <cache_dir>/synth/<hash> --synth-list image_sets/val.txt] [--frames 40]

Per frame: the distance from the camera to the centroid of the annotated objects' origins
(``meta.mat`` poses, metres) and the camera's elevation above the table seen from there
(degrees): the angle between that line of sight and the dominant plane of the frame's
unlabelled depth (``symlit.synth.twin.fit_support_plane``, RANSAC, 1 cm). Prints each
frame and the range and median of both sources; ``conf/scene/textured.yaml`` is set from it.
"""

from __future__ import annotations

import argparse
import math
import statistics
from pathlib import Path

import numpy as np

from symlit.data.ycb import read_frame, read_frame_list
from symlit.synth.twin import fit_support_plane


def camera_pose(root: Path, frame_id: str, rng: np.random.Generator) -> tuple[float, float]:
    """(distance in metres, elevation in degrees) of one frame's camera."""
    frame = read_frame(root, frame_id, load_color=False)
    centre = frame.meta.poses[:, :, 3].mean(0)
    normal, _, _ = fit_support_plane(frame.depth, frame.label, frame.meta.intrinsics, rng)
    distance = float(np.linalg.norm(centre))
    return distance, math.degrees(math.asin(abs(float(centre @ normal)) / distance))


def summary(root: Path, listing: str, frames: int, verbose: bool) -> None:
    rng = np.random.default_rng(0)
    poses = []
    for frame_id in read_frame_list(root / listing)[:frames]:
        distance, elevation = camera_pose(root, frame_id, rng)
        poses.append((distance, elevation))
        if verbose:
            print(f"  {frame_id}: {distance:.2f} m, {elevation:.0f} deg")
    distances, elevations = zip(*poses, strict=True)
    print(
        f"{root / listing}: {len(poses)} frames; distance {min(distances):.2f} to "
        f"{max(distances):.2f} m (median {statistics.median(distances):.2f}), elevation "
        f"{min(elevations):.0f} to {max(elevations):.0f} deg "
        f"(median {statistics.median(elevations):.0f})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path("../shared/ycb"))
    parser.add_argument("--list", default="image_sets/real_val.txt")
    parser.add_argument("--synth", type=Path, default=None)
    parser.add_argument("--synth-list", default="image_sets/val.txt")
    parser.add_argument("--frames", type=int, default=40)
    args = parser.parse_args()
    summary(args.root, args.list, args.frames, verbose=True)
    if args.synth is not None:
        summary(args.synth, args.synth_list, args.frames, verbose=False)


if __name__ == "__main__":
    main()
