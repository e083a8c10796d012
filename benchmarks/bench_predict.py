"""Time `symlit.predict` and `symlit.Detector`: network inference in objects per second,
milliseconds per frame end to end, and the geometric method's milliseconds per object.

    python benchmarks/bench_predict.py [--ckpt RUN/checkpoints/best.ckpt (default: shipped)] \
        [--frames image_sets/real_val.txt] [--root ../shared/ycb] [--threads 2] [--repeats 3] \
        [overrides of conf/predict.yaml, e.g. data.batch_size=32]

On the frames of ``--frames`` (by default the 10 shared real validation frames, 50
instances), in batches of ``data.batch_size``, best of ``--repeats`` passes:

- reading: the frames' files decoded, their instances listed and every instance's sample
  cut (per object);
- the network's forward pass alone, reading excluded (objects/s);
- the forward pass and the default fusion (RANSAC + verification, with the checkpoint's
  class templates) and the paper's fusion (``inference=paper``), reading excluded
  (objects/s);
- end to end: ``symlit.predict`` on the frames as the command runs it (model loading,
  reading, detection, ``predictions.jsonl``), without and with the overlays (ms/frame,
  and objects/s without them);
- the Python API: ``Detector.detect`` on each frame's arrays (decoded beforehand), the
  model loaded once (objects/s, beside ``symlit.predict``'s);
- the geometric method per object, its frame already read (ms/object).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable

import hydra
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from symlit.checkpoints import load_module
from symlit.data.collate import collate_samples
from symlit.data.dataset import FrameInstanceDataset
from symlit.data.samples import SampleConfig
from symlit.data.ycb import read_frame, read_frame_list
from symlit.detector import Detector
from symlit.network_planes import InferenceConfig
from symlit.paths import CONFIG_DIR
from symlit.predict import predict
from symlit.predictors import GeometricPredictor


def best_of(repeats: int, work: Callable[[], None]) -> float:
    """The fastest of ``repeats`` runs of ``work`` after one warm-up, seconds."""
    work()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", default="default", help="a checkpoint; default: shipped")
    parser.add_argument("--frames", default="image_sets/real_val.txt")
    parser.add_argument("--root", default="../shared/ycb")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    args, extra = parser.parse_known_args()
    torch.set_num_threads(args.threads)
    overrides = [f"frames={args.frames}", f"data.root={args.root}", "data.num_workers=0", *extra]
    cfgs = {}
    for name in ("default", "paper"):
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            cfgs[name] = compose("predict", overrides=[*overrides, f"inference={name}"])
    cfg = cfgs["default"]
    module, sample_settings = load_module(args.ckpt)
    data = {**OmegaConf.to_container(cfg.data, resolve=True), **sample_settings}
    config = SampleConfig(
        **{key: data[key] for key in SampleConfig.__dataclass_fields__ if key in data}
    )
    frame_ids = read_frame_list(f"{args.root}/{args.frames}")

    def read(frame_id: str, load_color: bool):
        return read_frame(args.root, frame_id, module.net.num_classes, load_color, False)

    def cut_all() -> list:
        dataset = FrameInstanceDataset(frame_ids, read, config, cfg.seed, True)
        return [dataset[i] for i in range(len(dataset))]

    dataset = FrameInstanceDataset(frame_ids, read, config, cfg.seed, True)
    objects = len(dataset)
    batch_size = data["batch_size"]

    reading = best_of(args.repeats, cut_all)
    samples = cut_all()
    batches = [collate_samples(samples[i : i + batch_size]) for i in range(0, objects, batch_size)]
    print(
        f"{objects} objects of {len(frame_ids)} frames, batches of {batch_size}, "
        f"{args.threads} thread(s), best of {args.repeats}"
    )
    print(f"  reading (decode + cut samples): {1e3 * reading / objects:.1f} ms per object")

    def forward() -> None:
        with torch.inference_mode():
            for batch in batches:
                module(batch)

    seconds = best_of(args.repeats, forward)
    print(f"  network forward, reading excluded: {objects / seconds:.0f} objects/s")
    for name in ("paper", "default"):
        inference = hydra.utils.instantiate(cfgs[name].inference)

        def detect(inference: InferenceConfig = inference) -> None:
            generator = torch.Generator().manual_seed(0)
            with torch.inference_mode():
                for batch in batches:
                    module.detect(batch, module(batch), inference, generator)

        seconds = best_of(args.repeats, detect)
        print(
            f"  network + fusion (inference={name}), reading excluded: "
            f"{objects / seconds:.0f} objects/s ({1e3 * seconds / objects:.1f} ms per object)"
        )
    with tempfile.TemporaryDirectory() as out:
        for views in ("[]", "[image]"):
            with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
                run = compose(
                    "predict",
                    overrides=[
                        *overrides,
                        f"ckpt_path={args.ckpt}",
                        f"out={out}",
                        f"views={views}",
                    ],
                )
            seconds = best_of(args.repeats, lambda run=run: predict(run))
            print(
                f"  symlit.predict end to end, views={views}: "
                f"{1e3 * seconds / len(frame_ids):.0f} ms per frame, {objects / seconds:.0f} "
                "objects/s"
            )
    detector = Detector.from_checkpoint(args.ckpt, overrides=[*overrides[1:]])
    frames = [read(frame_id, True) for frame_id in frame_ids]
    class_ids = list(range(1, module.net.num_classes + 1))  # the label image holds class ids

    def detect_frames() -> None:
        for frame in frames:
            detector.detect(
                frame.color, frame.depth, frame.label, frame.meta.intrinsics, None, class_ids
            )

    seconds = best_of(args.repeats, detect_frames)
    print(
        f"  Detector.detect per frame, arrays in memory, model loaded once: "
        f"{objects / seconds:.0f} objects/s ({1e3 * seconds / len(frame_ids):.0f} ms per frame)"
    )
    geometric = GeometricPredictor(hydra.utils.instantiate(cfg.baseline), cfg.seed, dataset.frame)
    timings = []
    for ref in dataset.instances:
        frame = dataset.frame(ref.frame)
        start = time.perf_counter()
        geometric.detect_instance(frame, ref.instance)
        timings.append(time.perf_counter() - start)
    print(
        f"  geometric method, frame read: median "
        f"{1e3 * statistics.median(timings[1:]):.0f} ms per object"
    )


if __name__ == "__main__":
    main()
