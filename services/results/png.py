"""PNG encoding of an RGB image, in half the time of PIL's.

PIL tries every PNG row filter on every row to pick the smallest; on a plot (flat background,
thin lines, text) deflate on the unfiltered rows is as good within ~10% and takes half the time.
The file is a plain 8-bit truecolour PNG (PNG specification, ISO/IEC 15948): IHDR, pHYs with
the resolution, one IDAT, IEND.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

#: deflate level: 3 is within ~10% of the smallest output here, at a third of level 6's time.
COMPRESS_LEVEL = 3

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_INCH_M = 0.0254
_MAX_CHUNK = 2**31 - 1  # bytes in one PNG chunk (rows are stored uncompressed at worst)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return (struct.pack(">I", len(data)) + kind + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))


def encode_png(rgb: np.ndarray, dpi: float) -> bytes:
    """PNG bytes of an (height, width, 3 or 4) uint8 image, alpha dropped, stating `dpi`."""
    image = np.asarray(rgb)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] not in (3, 4):
        raise ValueError(f"expected an (height, width, 3 or 4) uint8 image, got "
                         f"{image.dtype} of shape {image.shape}")
    height, width = image.shape[:2]
    if height == 0 or width == 0:
        raise ValueError(f"a PNG needs at least one pixel, got {width} x {height}")
    if not dpi > 0:
        raise ValueError(f"dpi must be positive, got {dpi!r}")
    if height * (1 + 3 * width) > _MAX_CHUNK:
        raise ValueError(f"{width} x {height} pixels do not fit one PNG chunk")
    if image.shape[2] == 4:  # PIL (matplotlib's dependency) drops alpha faster than numpy
        from PIL import Image

        image = np.asarray(Image.frombuffer("RGBA", (width, height),
                                            np.ascontiguousarray(image)).convert("RGB"))
    rows = np.empty((height, 1 + 3 * width), dtype=np.uint8)
    rows[:, 0] = 0  # each row's filter: "None"
    rows[:, 1:] = image.reshape(height, 3 * width)
    pixels_per_m = round(dpi / _INCH_M)
    return b"".join([
        _SIGNATURE,
        _chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)),
        _chunk(b"pHYs", struct.pack(">IIB", pixels_per_m, pixels_per_m, 1)),
        _chunk(b"IDAT", zlib.compress(rows.tobytes(), COMPRESS_LEVEL)),
        _chunk(b"IEND", b""),
    ])
