"""Where the gap between renders and the sensor lies: one checkpoint on real frames, on
their digital twins, and on the two mixes of real and twin colour and depth.

    python benchmarks/twin_gap.py --ckpt CKPT [--root ../shared/ycb] \
        [--list image_sets/real_val.txt] [--twins DIR] [--seeds 0,1,2] \
        [--figure docs/twin_frame.png --figure-frame data/0002/000009]

The twins are rendered by ``python -m symlit.synth twin`` (into ``--twins``, or a
temporary folder) unless ``--twins`` already holds them. Five datasets in the YCB-Video
layout are laid out of links to the frames' files:

- ``real``: the real frames;
- ``twin``: the twins, with their own labels;
- ``twin, real labels``: the twins' colour and depth, the real labels;
- ``real colour + twin depth`` and ``twin colour + real depth``: the real labels.

Each is scored by ``python -m symlit.evaluate`` for the network alone
(``inference.verification.templates=null``) and the paper's fusion (``inference=paper``),
at each seed; the table gives all-bin and per-bin PxR at 1 cm (means over the seeds).
Twins of frames measured on are for this diagnosis only: never train on them.
``--figure`` draws one frame beside its twin: colour above, depth below (the same scale,
black where missing).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
from seeds import BINS, evaluate, seed_list

from symlit.data.ycb import read_frame, read_frame_list
from symlit.frame_ids import normalise_frame_id

#: (name, colour from, depth from, labels from); "real" or "twin".
VARIANTS = (
    ("real", "real", "real", "real"),
    ("twin", "twin", "twin", "twin"),
    ("twin, real labels", "twin", "twin", "real"),
    ("real colour + twin depth", "real", "twin", "real"),
    ("twin colour + real depth", "twin", "real", "real"),
)
MODES = (
    ("network alone", ["inference.verification.templates=null"]),
    ("paper's fusion", ["inference=paper"]),
)


def lay_out(out: Path, sources: dict[str, Path], frames: list[str], listing: str, pick) -> None:
    """A YCB-layout root of links: annotation from the real root, each file of each frame
    from the source ``pick`` names for it."""
    out.mkdir(parents=True)
    real = sources["real"]
    for name in ("classes.txt", "symmetries.txt", "models"):
        (out / name).symlink_to((real / name).resolve())
    (out / "image_sets").mkdir()
    (out / "image_sets" / Path(listing).name).write_text("".join(f"{f}\n" for f in frames))
    for frame_id in frames:
        (out / frame_id).parent.mkdir(parents=True, exist_ok=True)
        for suffix, source in pick.items():
            target = (sources[source] / f"{frame_id}-{suffix}").resolve()
            (out / f"{frame_id}-{suffix}").symlink_to(target)


def draw_pair(real_root: Path, twin_root: Path, frame_id: str, path: Path) -> None:
    """A frame (left) beside its twin (right): colour above, depth below, half size."""
    real, twin = read_frame(real_root, frame_id), read_frame(twin_root, frame_id)
    valid = real.depth[real.depth > 0]
    low, high = np.percentile(valid, 1), np.percentile(valid, 99)

    def depth_image(depth: np.ndarray) -> np.ndarray:
        scaled = np.clip((depth - low) / (high - low), 0, 1)
        coloured = cv2.applyColorMap((255 * (1 - scaled)).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
        return np.where((depth > 0)[..., None], coloured, 0)

    rows = [
        np.concatenate([real.color[..., ::-1], twin.color[..., ::-1]], 1),
        np.concatenate([depth_image(real.depth), depth_image(twin.depth)], 1),
    ]
    image = np.concatenate(rows, 0)
    image = cv2.resize(image, (image.shape[1] // 2, image.shape[0] // 2), cv2.INTER_AREA)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), image)
    print(f"wrote {path} ({frame_id}: real left, twin right)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", type=Path, required=True)
    parser.add_argument("--root", type=Path, default=Path("../shared/ycb"))
    parser.add_argument("--list", default="image_sets/real_val.txt")
    parser.add_argument("--twins", type=Path, default=None)
    parser.add_argument("--seeds", type=seed_list, default=[0], help="e.g. 0,1,2")
    parser.add_argument("--figure", type=Path, default=None)
    parser.add_argument("--figure-frame", default=None, help="default: the list's first")
    args = parser.parse_args()
    root = args.root.resolve()
    frames = read_frame_list(root / args.list)
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        twins = args.twins or scratch / "twins"
        if not all((twins / f"{f}-color.png").is_file() for f in frames):
            print(f"rendering the twins of {len(frames)} frames into {twins}")
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "symlit.synth",
                    "twin",
                    f"root={root}",
                    f"frames={args.list}",
                    f"out={twins}",
                ],
                check=True,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )
        sources = {"real": root, "twin": twins.resolve()}
        if args.figure is not None:
            frame_id = args.figure_frame or frames[0]
            draw_pair(root, twins, normalise_frame_id(frame_id), args.figure)
        rows: dict[tuple[str, str], list[dict]] = {}
        for number, (name, colour, depth, label) in enumerate(VARIANTS):
            variant = scratch / f"variant{number}"
            pick = {"color.png": colour, "depth.png": depth, "label.png": label}
            pick["meta.mat"] = "real"
            lay_out(variant, sources, frames, args.list, pick)
            for mode, overrides in MODES:
                for seed in args.seeds:
                    out = scratch / f"eval{number}_{mode[:4]}_{seed}"
                    data = [
                        "data=ycb",
                        f"data.root={variant}",
                        f"data.test_list=image_sets/{Path(args.list).name}",
                        "metrics=[]",
                    ]
                    table, _ = evaluate(args.ckpt, [*data, *overrides, f"seed={seed}"], out)
                    figures = {b: table[b]["pxr"] for b in BINS}
                    rows.setdefault((name, mode), []).append(figures)
                    print(f"{name} / {mode} / seed {seed}: {figures}", flush=True)
    print(f"\nPxR at 1 cm, mean of seeds {args.seeds} (< 60 / 60-80 / >= 80 % / all):")
    print("| frames | network alone | paper's fusion |")
    print("| --- | --- | --- |")
    for name, *_ in VARIANTS:
        cells = []
        for mode, _ in MODES:
            means = [np.mean([r[b] for r in rows[(name, mode)]]) for b in BINS]
            cells.append(" / ".join(f"{m:.3f}" for m in means))
        print(f"| {name} | {cells[0]} | {cells[1]} |")


if __name__ == "__main__":
    main()
