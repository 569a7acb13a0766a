"""Read an image file, refusing a truncated or corrupt one with a reason.

``cv2.imread`` decodes a truncated or bit-flipped JPEG into an image (the missing part grey,
the damaged part smeared) and says so only by a libjpeg warning on the process's stderr:
detections on it land at wrong places with nothing to tell. ``read_image`` checks the file's
structure (JPEG: start and end markers; PNG: signature and the closing IEND chunk), decodes
the bytes with ``cv2.imdecode`` while catching what the decoder writes to stderr, and refuses
the image when it reports damage ("Corrupt JPEG data", "Premature end of JPEG file",
"libpng error" ...).

The stderr capture redirects file descriptor 2 for the duration of one decode: meant for the
single-threaded command line (``lettuce-harvester detect``), not for a node's executor.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

JPEG_SOI = b"\xff\xd8"
JPEG_EOI = b"\xff\xd9"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_IEND = b"IEND\xaeB`\x82"
DAMAGE_WORDS = ("corrupt", "premature end", "error", "invalid", "bad ", "truncat",
                "extraneous bytes", "crc")
"""Decoder messages that mean the picture is not the one in the file."""


@contextlib.contextmanager
def _captured_stderr() -> Iterator[list[str]]:
    """What the C libraries write to fd 2 inside the block (the list gets one string)."""
    out: list[str] = []
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield out
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            out.append(tmp.read().decode("utf-8", "replace"))


def structure_problem(data: bytes, suffix: str) -> str:
    """Why ``data`` (a .jpg / .jpeg / .png file's bytes) is not a whole file, or ''."""
    suffix = suffix.lower()
    if suffix in (".jpg", ".jpeg"):
        if not data.startswith(JPEG_SOI):
            return "not a JPEG file (no start-of-image marker)"
        if JPEG_EOI not in data.rstrip(b"\x00")[-64:]:
            return "truncated JPEG file (no end-of-image marker)"
    elif suffix == ".png":
        if not data.startswith(PNG_SIGNATURE):
            return "not a PNG file (no PNG signature)"
        if PNG_IEND not in data[-64:]:
            return "truncated PNG file (no IEND chunk)"
    return ""


def read_image(path: str | Path) -> tuple[np.ndarray | None, str]:
    """The image (BGR uint8) and '' or None and the reason it is refused."""
    import cv2

    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        return None, f"cannot read the file: {exc.strerror or exc}"
    if not data:
        return None, "empty file"
    problem = structure_problem(data, p.suffix)
    if problem:
        return None, problem
    with _captured_stderr() as said:
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    text = " ".join(said).strip()
    if image is None:
        return None, "cannot read the file as an image" + (f" ({text})" if text else "")
    if text and any(w in text.lower() for w in DAMAGE_WORDS):
        return None, f"damaged image data: {' '.join(text.split())[:200]}"
    return image, ""
