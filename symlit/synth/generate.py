"""Write a synthetic dataset in exactly the YCB-Video layout.

    out/
      classes.txt  symmetries.txt  models/<class>/points.xyz
      data/<scene>/<frame>-{color,depth,label}.png  data/<scene>/<frame>-meta.mat
      image_sets/{train,val,test}.txt   (split by scene, relative to data/)
      synth.json                        (the generator's parameters)

The same arguments give byte-identical files: every scene draws from its own seeded
generator, and the MATLAB header's creation date is replaced by a fixed text.
"""

from __future__ import annotations

import colorsys
import io
import json
import math
import multiprocessing
import os
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import scipy.io
import torch

from symlit.data.meshes import read_textured_mesh
from symlit.data.ycb import (
    DatasetError,
    read_classes,
    read_model_points,
    read_symmetries,
    write_annotation,
)
from symlit.progress import with_progress
from symlit.synth.mesh_frame import (
    RenderMesh,
    render_mesh_frame,
    sample_backdrop,
)
from symlit.synth.scene import (
    ObjectClass,
    RenderedFrame,
    SceneConfig,
    render_frame,
    sample_appearance,
    sample_camera,
    sample_layout,
)
from symlit.synth.shapes import PointModel, procedural_library, stable_rest_axes

#: Bump when the generator's output changes for the same parameters (invalidates caches).
GENERATOR_VERSION = 1
#: The same for the textured-mesh renderer's frames only (surfel caches keep their keys).
MESH_RENDERER_VERSION = 2
#: Model points written per procedural class (about YCB-Video's 2620).
MODEL_POINTS = 2600
_MAT_HEADER = b"MATLAB 5.0 MAT-file, written by symlit.synth"


def _palette(count: int) -> list[np.ndarray]:
    """Distinct, fairly saturated colours, the same for the same count."""
    return [np.array(colorsys.hsv_to_rgb((k * 0.618034) % 1.0, 0.65, 0.85)) for k in range(count)]


def procedural_classes(render_spacing: float) -> list[ObjectClass]:
    """The procedural library as renderable classes (ids 1..n in library order)."""
    classes = []
    for class_id, shape in enumerate(procedural_library(), start=1):
        surfels = shape.sample(render_spacing)
        area = len(surfels.points) * render_spacing**2
        model = shape.sample(math.sqrt(area / MODEL_POINTS))
        classes.append(
            ObjectClass(
                class_id=class_id,
                name=shape.name,
                shape=shape,
                surfels=surfels,
                model_points=model.points,
                symmetry=shape.symmetry,
                color=np.asarray(shape.color),
                rest_axes=shape.rest_axes,
            )
        )
    return classes


def model_classes(
    models_root: str | Path,
    symmetries: str | Path,
    classes_file: str | Path | None = None,
    meshes_root: str | Path | None = None,
) -> list[ObjectClass]:
    """Real model point sets as renderable classes.

    Class names come from ``classes_file``, else from ``classes.txt`` beside
    ``models_root``, else from the sorted folder names under ``models_root``. With
    ``meshes_root`` every class is rendered from its textured mesh
    (``<meshes_root>/<class>/textured.obj``, in the model points' frame) and rests in the
    mesh's stable poses; the model points stay what the dataset's annotation holds.
    """
    models_root = Path(models_root)
    if classes_file is None and (models_root.parent / "classes.txt").is_file():
        classes_file = models_root.parent / "classes.txt"
    if classes_file is not None:
        names = read_classes(classes_file)
    else:
        names = sorted(p.name for p in models_root.iterdir() if (p / "points.xyz").is_file())
        if not names:
            raise DatasetError(f"{models_root}: no <class>/points.xyz model folders found")
    annotations = read_symmetries(symmetries, num_classes=len(names))
    classes = []
    for class_id, (name, symmetry, color) in enumerate(
        zip(names, annotations, _palette(len(names)), strict=True), start=1
    ):
        points = read_model_points(models_root / name / "points.xyz").astype(np.float64)
        shape = PointModel(name=name, points=points, symmetry=symmetry, color=tuple(color))
        mesh, rest_axes, rest_weights = None, shape.rest_axes, None
        if meshes_root is not None:
            mesh = read_textured_mesh(Path(meshes_root) / name)
            rest_axes, rest_weights = stable_rest_axes(mesh)
        classes.append(
            ObjectClass(
                class_id=class_id,
                name=name,
                shape=shape,
                surfels=shape.sample(),
                model_points=points,
                symmetry=symmetry,
                color=color,
                rest_axes=rest_axes,
                rest_weights=rest_weights,
                mesh=mesh,
            )
        )
    return classes


def render_meshes_of(classes: list[ObjectClass]) -> list[RenderMesh] | None:
    """The classes' meshes prepared for rendering, or None where they are surfels."""
    if any(item.mesh is None for item in classes):
        return None
    return [RenderMesh.prepare(item.mesh) for item in classes]


def write_classes(out: Path, classes: list[ObjectClass]) -> None:
    """The classes' ``classes.txt``, ``symmetries.txt`` and model points."""
    write_annotation(
        out,
        [item.name for item in classes],
        [item.symmetry for item in classes],
        [item.model_points for item in classes],
    )


def write_meta(path: Path, fields: dict[str, np.ndarray]) -> None:
    """A ``-meta.mat`` whose bytes depend on the fields alone (no creation date)."""
    buffer = io.BytesIO()
    scipy.io.savemat(buffer, fields, do_compression=False)
    data = bytearray(buffer.getvalue())
    data[:116] = _MAT_HEADER.ljust(116, b" ")
    path.write_bytes(bytes(data))


def _write_png(path: Path, image: np.ndarray, compression: int = 1) -> None:
    if not cv2.imwrite(str(path), image, [cv2.IMWRITE_PNG_COMPRESSION, compression]):
        raise OSError(f"{path}: could not write image")


def write_frame(
    stem: Path, frame: RenderedFrame, depth_factor: float, png_compression: int
) -> None:
    """A rendered frame's four YCB-Video files, ``<stem>-{color,depth,label}.png`` and
    ``<stem>-meta.mat`` (with the renderer's own ``occlusion`` beside the usual fields)."""
    _write_png(Path(f"{stem}-color.png"), frame.color, png_compression)
    _write_png(Path(f"{stem}-depth.png"), frame.depth, png_compression)
    _write_png(Path(f"{stem}-label.png"), frame.label)  # a few values: level 1 is enough
    centres = frame.poses[:, :, 3] @ frame.intrinsics.T
    write_meta(
        Path(f"{stem}-meta.mat"),
        {
            "cls_indexes": frame.class_ids.reshape(-1, 1).astype(np.float64),
            "poses": frame.poses.transpose(1, 2, 0),
            "intrinsic_matrix": frame.intrinsics,
            "factor_depth": np.array([[depth_factor]], dtype=np.float64),
            "center": centres[:, :2] / centres[:, 2:],
            "occlusion": frame.occlusion.reshape(-1, 1),
        },
    )


@dataclass(frozen=True)
class SceneJob:
    out: Path
    scene: int
    frames: int
    seed: int
    png_compression: int


def render_scene(
    job: SceneJob,
    classes: list[ObjectClass],
    config: SceneConfig,
    meshes: list[RenderMesh] | None = None,
) -> list[dict]:
    """Render and write every frame of one scene, from the classes' textured ``meshes``
    where given (:func:`render_meshes_of`), else their surfels; returns per-instance
    statistics."""
    rng = np.random.default_rng([job.seed, job.scene])
    layout = sample_layout(classes, config, rng)
    intrinsics = np.array(config.cameras[int(rng.integers(len(config.cameras)))], dtype=float)
    # Its own stream: the appearance settings leave the layouts and cameras as they are.
    appearance = sample_appearance(
        classes, layout, config, np.random.default_rng([job.seed, job.scene, 1])
    )
    backdrop = None
    if meshes is not None:
        backdrop = sample_backdrop(np.random.default_rng([job.seed, job.scene, 2]))
    folder = job.out / "data" / f"{job.scene:04d}"
    folder.mkdir(parents=True, exist_ok=True)
    stats = []
    for frame_number in range(1, job.frames + 1):
        world_to_camera, translation = sample_camera(layout, config, rng)
        if meshes is None:
            frame = render_frame(
                classes, layout, world_to_camera, translation, intrinsics, config, rng, appearance
            )
        else:
            frame = render_mesh_frame(
                classes,
                meshes,
                layout,
                world_to_camera,
                translation,
                intrinsics,
                config,
                rng,
                backdrop,
            )
        write_frame(folder / f"{frame_number:06d}", frame, config.depth_factor, job.png_compression)
        frame_id = f"{job.scene:04d}/{frame_number:06d}"
        stats.extend(
            {"frame": frame_id, "class_id": int(c), "occlusion": float(o)}
            for c, o in zip(frame.class_ids, frame.occlusion, strict=True)
        )
    return stats


# Worker processes get the classes once, not with every scene.
_WORKER_STATE: tuple[list[ObjectClass], SceneConfig, list[RenderMesh] | None] | None = None


def _render_classes(
    models_root: str | Path | None,
    symmetries: str | Path | None,
    classes_file: str | Path | None,
    meshes_root: str | Path | None,
    render_spacing: float,
) -> list[ObjectClass]:
    """The real models' classes (:func:`model_classes`) where ``models_root`` is given,
    else the procedural library's (:func:`procedural_classes`)."""
    if models_root is None:
        if meshes_root is not None:
            raise ValueError("meshes_root renders real models: it needs models_root too")
        return procedural_classes(render_spacing)
    if symmetries is None:
        raise ValueError("rendering real models needs their symmetries file too")
    return model_classes(models_root, symmetries, classes_file, meshes_root)


def _exit_with(parent: int) -> None:
    """Poll the parent process; exit this worker once it is gone (a ``kill -9`` of the
    parent leaves spawned pool workers blocked on their queue forever otherwise)."""
    while True:
        time.sleep(1.0)
        if os.getppid() != parent:
            os._exit(1)


def _init_worker(
    source: tuple[str | Path | None, str | Path | None, str | Path | None, float],
    config: SceneConfig,
    parent: int,
) -> None:
    """Build the classes from ``source`` (:func:`_render_classes`' arguments) here: sent
    with the worker's start (4 to 12 MB), they would be read only after its imports, and
    the pool starts its next worker only once the last has read its start."""
    global _WORKER_STATE
    classes = _render_classes(*source)
    _WORKER_STATE = (classes, config, render_meshes_of(classes))
    torch.set_num_threads(1)  # one process per core: threads would only compete
    threading.Thread(target=_exit_with, args=(parent,), daemon=True).start()


def _render_in_worker(job: SceneJob) -> list[dict]:
    assert _WORKER_STATE is not None
    return render_scene(job, *_WORKER_STATE)


def split_scenes(scenes: int, seed: int, fractions=(0.8, 0.1, 0.1)) -> dict[str, list[int]]:
    """Assign whole scenes to train/val/test (no scene in two splits)."""
    order = np.random.default_rng([seed, 2**31]).permutation(scenes).tolist()
    n_val = max(1, round(scenes * fractions[1])) if scenes >= 3 else 0
    n_test = max(1, round(scenes * fractions[2])) if scenes >= 3 else 0
    n_train = scenes - n_val - n_test
    return {
        "train": sorted(order[:n_train]),
        "val": sorted(order[n_train : n_train + n_val]),
        "test": sorted(order[n_train + n_val :]),
    }


def generate_dataset(
    out: str | Path,
    scenes: int,
    frames_per_scene: int,
    seed: int,
    config: SceneConfig,
    models_root: str | Path | None = None,
    symmetries: str | Path | None = None,
    classes_file: str | Path | None = None,
    meshes_root: str | Path | None = None,
    workers: int = 1,
    progress: bool = True,
    png_compression: int = 1,
    only_scenes: Sequence[int] | None = None,
) -> list[dict]:
    """Render ``scenes x frames_per_scene`` frames into ``out`` (YCB-Video layout).

    Args:
        out: dataset root to write.
        scenes: number of object layouts.
        frames_per_scene: camera views of each layout.
        seed: seeds everything; the same arguments give byte-identical files.
        config: scene, camera and sensor settings.
        models_root: render these real models (``<class>/points.xyz``) instead of the
            procedural library; needs ``symmetries``.
        symmetries: ``symmetries.txt`` of the real models.
        classes_file: class order of the real models (default: see :func:`model_classes`).
        meshes_root: render the real models from their textured meshes
            (``<class>/textured.obj``) instead of surfels of their points.
        workers: processes rendering scenes in parallel (output does not depend on it).
        progress: show a progress bar.
        png_compression: zlib level (0-9) of the colour and depth PNGs. The pixels do not
            depend on it; 0 (stored) files are about twice the size of level 1 ones and
            decode about 3.7 times faster (``benchmarks/bench_png.py``), which matters when
            a CPU both reads and trains.
        only_scenes: render only these scenes (numbers 0..scenes-1), each as the whole
            dataset would (a scene's frames depend on the seed and its number alone): the
            redraw of damaged frames. The annotation and the frame lists are written whole.

    Returns:
        One dict per rendered instance: ``frame``, ``class_id``, ``occlusion`` (the
        renderer's own).
    """
    if scenes < 1 or frames_per_scene < 1:
        raise ValueError(
            f"scenes and frames_per_scene must be >= 1, got {scenes}, {frames_per_scene}"
        )
    if not 0 <= png_compression <= 9:
        raise ValueError(f"png_compression must lie in 0..9, got {png_compression}")
    out = Path(out)
    source = (models_root, symmetries, classes_file, meshes_root, config.render_spacing)
    classes = _render_classes(*source)
    out.mkdir(parents=True, exist_ok=True)
    write_classes(out, classes)
    numbers = range(scenes) if only_scenes is None else sorted(set(only_scenes))
    jobs = [SceneJob(out, scene, frames_per_scene, seed, png_compression) for scene in numbers]
    stats: list[dict] = []
    description = f"Rendering {len(jobs) * frames_per_scene} frames"
    if workers > 1:
        # Spawned, not forked: a fork after torch has started its thread pool deadlocks.
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            workers,
            mp_context=context,
            initializer=_init_worker,
            initargs=(source, config, os.getpid()),
        ) as pool:
            rendered = pool.map(_render_in_worker, jobs)
            for scene_stats in with_progress(
                rendered, description, total=len(jobs), enabled=progress, transient=False
            ):
                stats.extend(scene_stats)
    else:
        meshes = render_meshes_of(classes)
        for job in with_progress(jobs, description, enabled=progress, transient=False):
            stats.extend(render_scene(job, classes, config, meshes))
    image_sets = out / "image_sets"
    image_sets.mkdir(exist_ok=True)
    for split, members in split_scenes(scenes, seed).items():
        lines = [
            f"{scene:04d}/{frame:06d}\n"
            for scene in members
            for frame in range(1, frames_per_scene + 1)
        ]
        (image_sets / f"{split}.txt").write_text("".join(lines))
    parameters = {
        "generator_version": GENERATOR_VERSION,
        "scenes": scenes,
        "frames_per_scene": frames_per_scene,
        "seed": seed,
        "png_compression": png_compression,
        "models_root": None if models_root is None else str(models_root),
        "symmetries": None if symmetries is None else str(symmetries),
        "meshes_root": None if meshes_root is None else str(meshes_root),
        "scene": asdict(config),
    }
    (out / "synth.json").write_text(json.dumps(parameters, indent=2, sort_keys=True) + "\n")
    return stats
