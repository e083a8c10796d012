"""Export a training checkpoint for shipping: the weights and class priors only.

    python -m symlit.export CKPT OUT [--commit HASH] [--command "python -m symlit.train ..."]
        [--templates ROOT] [--depth-gap METRES]

Keeps what detection needs (:data:`symlit.checkpoints.EXPORTED_KEYS`), drops the optimizer
and loop state, and records the provenance given and the source's SHA-256; the result
opens with ``torch.load(..., weights_only=True)``. ``--templates ROOT`` draws the class
templates again from the class library under ROOT (``classes.txt``, ``symmetries.txt``,
``models/``) with the number of model points of ``conf/verification/default.yaml``, for a
checkpoint trained when that number was another, and records it; ``symlit/pretrained/ycb.ckpt``
was made so (docs/model_card.md). ``--depth-gap M`` stores the ``data.depth_gap`` a
checkpoint was trained with where it did not store it (those written before 6eeb068).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hydra import compose, initialize_config_dir

from symlit.checkpoints import export_checkpoint
from symlit.detector import class_library
from symlit.errors import InputError, exit_on_bad_input
from symlit.geometry import Templates
from symlit.paths import CONFIG_DIR


def library_templates(root: Path) -> Templates:
    """The class templates of the class library under ``root``, with the model points and
    normal neighbours of ``conf/verification/default.yaml``."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("predict", overrides=[f"data.root={root}"])
    library = class_library(cfg)
    if library is None:
        raise InputError(f"--templates {root}: expected classes.txt, symmetries.txt and models/")
    verification = cfg.inference.verification
    return library.templates(verification.templates.points, verification.neighbours)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ckpt", type=Path, help="a checkpoint written by symlit.train")
    parser.add_argument("out", type=Path, help="the file to write")
    parser.add_argument("--commit", default=None, help="the commit it was trained at")
    parser.add_argument("--command", default=None, help="the command that trained it")
    parser.add_argument(
        "--templates", type=Path, default=None, help="draw the class templates from this root"
    )
    parser.add_argument(
        "--depth-gap",
        type=float,
        default=None,
        help="the data.depth_gap (m) it was trained with, where the checkpoint lacks it",
    )
    args = parser.parse_args(argv)
    if args.depth_gap is not None and not args.depth_gap > 0:
        parser.error(f"--depth-gap: {args.depth_gap} (expected a distance > 0, metres)")
    provenance = {key: getattr(args, key) for key in ("commit", "command")}
    provenance = {key: value for key, value in provenance.items() if value is not None}
    templates = None
    if args.templates is not None:
        templates = exit_on_bad_input(lambda: library_templates(args.templates))
        provenance["class_templates"] = f"{templates.points.shape[1]} model points per class" + (
            "" if templates.colours is None else ", with the meshes' grey levels"
        )
    settings = None
    if args.depth_gap is not None:
        settings = {"depth_gap": args.depth_gap}
        provenance["input_config"] = f"depth_gap {args.depth_gap} m given at export"
    exported = exit_on_bad_input(
        lambda: export_checkpoint(
            args.ckpt, args.out, templates=templates, input_settings=settings, **provenance
        )
    )
    size = args.out.stat().st_size / 2**20
    print(f"wrote {args.out} ({size:.1f} MB; {sorted(exported)})", file=sys.stdout)


if __name__ == "__main__":
    main()
