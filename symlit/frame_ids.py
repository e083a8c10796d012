"""Frame ids of the YCB-Video layout, as lists, predictions files and commands write them."""

from __future__ import annotations


def normalise_frame_id(entry: str) -> str:
    """A frame id relative to the dataset root, without suffix.

    Accepts both conventions: relative to the root (``data/0048/000001``,
    ``data_syn/000123``) and relative to ``data/`` (``0048/000001``, the dataset's own
    ``image_sets/`` convention).
    """
    entry = entry.strip().strip("/")
    first = entry.split("/", 1)[0]
    if first == "data" or first.startswith("data_"):
        return entry
    return f"data/{entry}"
