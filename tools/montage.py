"""Tile the PNGs that ``warp-sphdem render`` wrote into one figure.

``python tools/montage.py OUT.png A.png B.png ... [--cols 3] [--scale 0.5]``

Row-major, white background, downscaled by ``--scale`` and stored with a 256-colour palette, so that a
six-panel figure stays near 150 kB.
"""

from __future__ import annotations

import argparse


def montage(paths, cols: int = 3, scale: float = 0.5):
    from PIL import Image  # Pillow comes with matplotlib (the viz extra)

    ims = [Image.open(p).convert("RGB") for p in paths]
    w = max(im.size[0] for im in ims)
    h = max(im.size[1] for im in ims)
    rows = (len(ims) + cols - 1) // cols
    sheet = Image.new("RGB", (w * min(cols, len(ims)), h * rows), "white")
    for k, im in enumerate(ims):
        sheet.paste(im, ((k % cols) * w, (k // cols) * h))
    if scale != 1.0:
        sheet = sheet.resize((max(1, int(sheet.size[0] * scale)), max(1, int(sheet.size[1] * scale))),
                             Image.LANCZOS)
    return sheet.quantize(colors=256)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", help="the PNG to write")
    ap.add_argument("images", nargs="+", help="the panels, row-major")
    ap.add_argument("--cols", type=int, default=3, help="panels per row (default 3)")
    ap.add_argument("--scale", type=float, default=0.5, help="size factor in (0, 4] (default 0.5)")
    a = ap.parse_args(argv)
    if a.cols < 1 or not 0.0 < a.scale <= 4.0:
        ap.error("--cols must be >= 1 and --scale in (0, 4]")
    montage(a.images, a.cols, a.scale).save(a.out, optimize=True)
    print(f"{len(a.images)} panels -> {a.out}")


if __name__ == "__main__":
    main()
