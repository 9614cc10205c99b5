#!/usr/bin/env python3
"""Convert an X window dump (`xwd -root`, 24/32 bits per pixel TrueColor) to PNG, with numpy + matplotlib.

    python scripts/xwd_to_png.py screen.xwd out.png [--crop X Y W H]
"""
from __future__ import annotations

import argparse
import struct
from pathlib import Path

import numpy as np

FIELDS = ("header_size file_version pixmap_format pixmap_depth width height xoffset byte_order bitmap_unit "
          "bitmap_bit_order bitmap_pad bits_per_pixel bytes_per_line visual_class red_mask green_mask "
          "blue_mask bits_per_rgb colormap_entries ncolors").split()


def read_xwd(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a TrueColor dump."""
    data = path.read_bytes()
    head = dict(zip(FIELDS, struct.unpack(">20I", data[:80])))
    if head["file_version"] != 7:
        raise ValueError(f"{path}: not an X11 window dump (version {head['file_version']})")
    if head["bits_per_pixel"] not in (24, 32):
        raise ValueError(f"{path}: {head['bits_per_pixel']} bits per pixel; only 24/32-bit TrueColor is read")
    start = head["header_size"] + 12 * head["ncolors"]
    h, w, stride, bpp = head["height"], head["width"], head["bytes_per_line"], head["bits_per_pixel"] // 8
    rows = np.frombuffer(data, dtype=np.uint8, count=h * stride, offset=start).reshape(h, stride)
    px = rows[:, : w * bpp].reshape(h, w, bpp).astype(np.uint32)
    order = range(bpp) if head["byte_order"] == 0 else range(bpp - 1, -1, -1)  # 0 = LSB first
    value = sum(px[..., i] << (8 * k) for k, i in enumerate(order))
    out = np.empty((h, w, 3), dtype=np.uint8)
    for c, mask in enumerate((head["red_mask"], head["green_mask"], head["blue_mask"])):
        shift = (mask & -mask).bit_length() - 1
        out[..., c] = ((value & mask) >> shift).astype(np.uint8)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("xwd", type=Path)
    ap.add_argument("png", type=Path)
    ap.add_argument("--crop", type=int, nargs=4, metavar=("X", "Y", "W", "H"))
    args = ap.parse_args(argv)
    img = read_xwd(args.xwd)
    if args.crop:
        x, y, w, h = args.crop
        img = img[y:y + h, x:x + w]
    import matplotlib.image

    args.png.parent.mkdir(parents=True, exist_ok=True)
    matplotlib.image.imsave(args.png, img)
    print(f"{args.png}: {img.shape[1]}x{img.shape[0]}")


if __name__ == "__main__":
    main()
