"""Person masks as 1-bit greyscale PNG files.

A mask is two-valued, so a 1-bit PNG holds it exactly, and every PNG reader (OpenCV's
``imread``, Pillow, browsers) opens it: OpenCV returns ``uint8`` 0/255, which
:func:`vimocap.vision.observations.read_mask` reads as any other mask.

Why not ``cv2.imencode``: at a camera's full resolution (e.g. 1088 x 1920) it spends most of its
time in zlib over one byte per pixel (also with ``IMWRITE_PNG_BILEVEL``, which packs after
filtering); packing eight pixels per byte first gives zlib an eighth of the data. The file is the
plain PNG of the specification (signature, IHDR, one IDAT, IEND, row filter 0), nothing else.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

__all__ = ["encode_mask_png", "PNG_SIGNATURE"]

#: The eight bytes every PNG file starts with.
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def encode_mask_png(mask, *, level: int = 1) -> bytes:
    """The bytes of a 1-bit greyscale PNG of ``mask`` (H, W): white (1) where ``mask > 0``, black
    elsewhere. level: zlib's compression level (0-9; 1 is fast and, for masks, nearly as small)."""
    m = np.asarray(mask)
    if m.ndim != 2 or m.shape[0] < 1 or m.shape[1] < 1:
        raise ValueError(f"mask: expected a non-empty (H, W) array, got shape {m.shape}")
    if not 0 <= int(level) <= 9:
        raise ValueError(f"level: expected 0-9, got {level!r}")
    h, w = m.shape
    rows = np.packbits(m > 0, axis=1)  # (H, ceil(W / 8)), the first pixel in the high bit as PNG wants
    scan = np.empty((h, rows.shape[1] + 1), np.uint8)
    scan[:, 0] = 0  # filter type 0 (None) on every row
    scan[:, 1:] = rows
    header = struct.pack(">IIBBBBB", w, h, 1, 0, 0, 0, 0)  # 1 bit, greyscale, deflate, filter 0, no interlace
    return (PNG_SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", zlib.compress(scan.tobytes(), int(level)))
            + _chunk(b"IEND", b""))
