"""Export a training checkpoint for shipping: the weights and class priors only.

    python -m symlit.export CKPT OUT [--commit HASH] [--command "python -m symlit.train ..."]

Keeps what detection needs (:data:`symlit.checkpoints.EXPORTED_KEYS`), drops the optimizer
and loop state, and records the provenance given and the source's SHA-256; the result
opens with ``torch.load(..., weights_only=True)``. ``symlit/pretrained/ycb.ckpt`` was made
so (docs/model_card.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from symlit.checkpoints import export_checkpoint
from symlit.errors import exit_on_bad_input


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ckpt", type=Path, help="a checkpoint written by symlit.train")
    parser.add_argument("out", type=Path, help="the file to write")
    parser.add_argument("--commit", default=None, help="the commit it was trained at")
    parser.add_argument("--command", default=None, help="the command that trained it")
    args = parser.parse_args(argv)
    provenance = {key: getattr(args, key) for key in ("commit", "command")}
    provenance = {key: value for key, value in provenance.items() if value is not None}
    exported = exit_on_bad_input(lambda: export_checkpoint(args.ckpt, args.out, **provenance))
    size = args.out.stat().st_size / 2**20
    print(f"wrote {args.out} ({size:.1f} MB; {sorted(exported)})", file=sys.stdout)


if __name__ == "__main__":
    main()
