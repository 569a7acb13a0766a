"""Image files for ``detect``: a truncated or corrupt JPEG / PNG is refused with a reason
(``cv2.imread`` decodes them into an image with heads at wrong places and exit 0)."""

from __future__ import annotations

from pathlib import Path

import pytest

cv2 = pytest.importorskip("cv2", reason="opencv not installed: pip install -r requirements.txt")

import numpy as np  # noqa: E402

from lettuce_harvester.perception.image_file import read_image, structure_problem  # noqa: E402


@pytest.fixture(scope="module")
def picture() -> np.ndarray:
    rng = np.random.default_rng(5)
    img = np.zeros((120, 160, 3), np.uint8)
    img[:, :, 1] = 90
    for _ in range(6):
        c = (int(rng.integers(20, 140)), int(rng.integers(20, 100)))
        cv2.circle(img, c, 15, (40, 200, 60), -1)
    return img


def _write(tmp_path: Path, name: str, data: bytes) -> Path:
    p = tmp_path / name
    p.write_bytes(data)
    return p


def test_whole_files_are_read(tmp_path: Path, picture: np.ndarray) -> None:
    for ext in (".jpg", ".png"):
        data = cv2.imencode(ext, picture)[1].tobytes()
        image, why = read_image(_write(tmp_path, f"x{ext}", data))
        assert why == "" and image is not None and image.shape == picture.shape


@pytest.mark.parametrize("ext", [".jpg", ".png"])
def test_truncated_files_are_refused(tmp_path: Path, picture: np.ndarray, ext: str) -> None:
    data = cv2.imencode(ext, picture)[1].tobytes()
    image, why = read_image(_write(tmp_path, f"t{ext}", data[: len(data) // 2]))
    assert image is None and "truncated" in why


def test_bit_flipped_jpeg_is_refused_with_the_decoders_words(tmp_path: Path,
                                                              picture: np.ndarray) -> None:
    data = bytearray(cv2.imencode(".jpg", picture)[1].tobytes())
    for k in range(20):
        data[len(data) // 3 + 31 * k] ^= 0x55
    image, why = read_image(_write(tmp_path, "f.jpg", bytes(data)))
    assert image is None and why.startswith("damaged image data") and "JPEG" in why


def test_structure_checks() -> None:
    assert structure_problem(b"GIF89a", ".jpg").startswith("not a JPEG")
    assert structure_problem(b"\x89PNG\r\n\x1a\n" + b"\x00" * 10, ".png").startswith(
        "truncated PNG")
    assert structure_problem(b"anything", ".bmp") == ""
