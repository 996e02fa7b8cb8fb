"""Image and text file I/O shared by the dataset formats: validated reads, atomic writes."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from jacquard.errors import DataError


def _process_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


FILE_MODE = 0o666 & ~_process_umask()  # what open() would give: 0644 under the usual umask 022


def fsync_directory(folder: Path) -> None:
    """Make a rename in ``folder`` durable (where the system allows opening a directory)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: str | Path, *, exclusive: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds.

    A killed process leaves at worst a hidden ``.tmp`` file, never a half-written ``path``. The file
    is synced before the rename and its folder after it, so a finished file survives a power loss,
    and it gets the mode a plain ``open`` would give (``mkstemp`` makes 0600 files that nobody else
    on a shared folder could read). ``exclusive``: never replace an existing ``path`` (the file is
    linked into place, and :class:`FileExistsError` raised if ``path`` exists by then).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp_path, FILE_MODE)
        if exclusive:
            _link_exclusive(tmp_path, path)
        else:
            os.replace(tmp_path, path)
        fsync_directory(path.parent)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def _link_exclusive(tmp: Path, path: Path) -> None:
    """Put ``tmp`` at ``path`` unless ``path`` exists (FileExistsError); atomic where links exist."""
    try:
        os.link(tmp, path)  # atomic, and fails where path exists
    except FileExistsError:
        raise
    except OSError:  # a file system without hard links: check, then rename (a narrow race remains)
        if path.exists():
            raise FileExistsError(path) from None
        os.replace(tmp, path)


def write_text_atomic(path: str | Path, text: str, *, exclusive: bool = False) -> None:
    """Write ``text`` to ``path`` through :func:`atomic_path` (``exclusive``: only if it does not exist)."""
    # newline="" keeps the line endings exactly as given (Jacquard uses CRLF).
    with atomic_path(path, exclusive=exclusive) as tmp, open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(text)


def _require(path: Path) -> None:
    if not path.is_file():
        raise DataError(path, "file is missing")


def read_text(path: str | Path) -> str:
    """A UTF-8 text file, or a DataError naming it."""
    path = Path(path)
    _require(path)
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise DataError(path, f"not a text file ({e.reason})") from None


def read_png(path: str | Path, channels: int) -> np.ndarray:
    """8-bit PNG as (H, W, 3) for ``channels=3`` or (H, W) for ``channels=1``."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    _require(path)
    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            if channels == 3:
                if mode not in ("RGB", "RGBA", "P"):
                    raise DataError(path, f"expected an RGB image, got mode {mode}")
                arr = np.asarray(im.convert("RGB"))
            else:
                if mode not in ("L", "1", "P", "I", "I;16"):
                    raise DataError(path, f"expected a single-channel image, got mode {mode}")
                arr = np.asarray(im.convert("L") if mode in ("1", "P") else im)
    except (UnidentifiedImageError, OSError, SyntaxError) as e:
        raise DataError(path, f"cannot read image ({e})") from None
    return arr


def write_png(path: str | Path, image: np.ndarray) -> None:
    from PIL import Image

    """An 8-bit PNG (grey or RGB), or a 16-bit grey one from a 2-D uint16 image (instance ids)."""
    image = np.asarray(image)
    if image.dtype != np.uint8 and not (image.dtype == np.uint16 and image.ndim == 2):
        raise ValueError(f"PNG images are written as uint8 (or 2-D uint16), got {image.dtype}")
    with atomic_path(path) as tmp:
        # Level 3 is 2.5× faster than the default 6 for a few percent larger files.
        Image.fromarray(image).save(tmp, format="PNG", compress_level=3)


def read_float_tiff(path: str | Path) -> np.ndarray:
    """A single-channel float32 TIFF (Jacquard depth), any compression tifffile can decode."""
    import tifffile

    path = Path(path)
    _require(path)
    try:
        arr = tifffile.imread(path)
    except Exception as e:  # tifffile raises many types for corrupt files
        raise DataError(path, f"cannot read TIFF ({type(e).__name__}: {e})") from None
    if arr.dtype != np.float32:
        raise DataError(path, f"expected float32 depth, got {arr.dtype}")
    if arr.ndim != 2:
        raise DataError(path, f"expected a single-channel image, got shape {arr.shape}")
    return arr


def write_float_tiff(path: str | Path, image: np.ndarray) -> None:
    """float32 TIFF with deflate compression: readable by tifffile, imageio and Pillow with no extra codec."""
    import tifffile

    image = np.asarray(image)
    if image.dtype != np.float32:
        raise ValueError(f"depth images are written as float32, got {image.dtype}")
    with atomic_path(path) as tmp:
        tifffile.imwrite(tmp, image, compression="zlib", photometric="minisblack")
