"""Printable markers at a physical size: PNG files (with DPI) or a PDF, one marker per page.

The marker is drawn with whole pixels per cell, and the resolution written into the file is
adjusted so that the black border's outer edge is exactly `length_mm` when printed at 100 %.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from pathlib import Path

from PIL import Image, ImageDraw

from roboeye.errors import UserError
from roboeye.fileio import atomic_write_bytes
from roboeye.vision.dictionary import Dictionary

MM_PER_INCH = 25.4
A4_MM = (210.0, 297.0)
#: Longest page side drawn (an A4 page at 1200 dpi is 14031 px).
MAX_PAGE_SIDE_PX = 20_000


def parse_ids(text: str, dictionary: Dictionary) -> list[int]:
    """Ids from "0-3,7" style ranges, checked against the dictionary size."""
    ids: list[int] = []
    try:
        for part in text.split(","):
            first, dash, last = part.strip().partition("-")
            lo, hi = int(first), int(last if dash else first)  # "3-" is not an id
            if not 0 <= lo <= hi < len(dictionary):  # checked before the range is built
                ids = []
                break
            ids += range(lo, hi + 1)
    except ValueError:
        raise UserError(f"--ids {text!r}: expected ids and ranges like 0-3,7") from None
    if not ids:
        raise UserError(f"--ids {text!r}: {dictionary.name} has ids 0..{len(dictionary) - 1}")
    return ids


def marker_page(
    dictionary: Dictionary,
    marker_id: int,
    length_mm: float,
    margin_mm: float,
    dpi: float,
    page_mm: tuple[float, float] | None = None,
) -> tuple[Image.Image, float]:
    """The marker with a white margin (or centred on a page) and the exact resolution."""
    cells = dictionary.marker_size + 2
    cell_px = max(1, round(length_mm / MM_PER_INCH * dpi / cells))
    marker = dictionary.marker_image(marker_id, cell_px)
    px_per_mm = cells * cell_px / length_mm
    if page_mm is None:
        size = (round((length_mm + 2 * margin_mm) * px_per_mm),) * 2
    else:
        size = (round(page_mm[0] * px_per_mm), round(page_mm[1] * px_per_mm))
    page = Image.new("L", size, 255)
    x0 = (size[0] - marker.shape[1]) // 2
    y0 = (size[1] - marker.shape[0]) // 2
    page.paste(Image.fromarray(marker), (x0, y0))
    if page_mm is not None:
        caption = f"{dictionary.name} id {marker_id}  {length_mm:g} mm (black border edge)"
        ImageDraw.Draw(page).text(
            (x0, y0 + marker.shape[0] + round(5 * px_per_mm)), caption, fill=0
        )
    return page, px_per_mm * MM_PER_INCH


def write_markers(
    dictionary: Dictionary,
    ids: Sequence[int],
    length_mm: float,
    output: str | os.PathLike[str],
    margin_mm: float = 5.0,
    dpi: float = 300.0,
) -> list[Path]:
    """A PDF (one A4 page per marker) if `output` ends in .pdf; else PNGs: `output` itself
    for one id ending in .png, or marker_<id>.png files in the directory `output`."""
    if length_mm <= 0 or margin_mm < 0 or dpi <= 0:
        raise UserError("--length-mm and --dpi must be positive, --margin-mm not negative")
    side_px = max(A4_MM[1], length_mm + 2 * margin_mm) / MM_PER_INCH * dpi
    if side_px > MAX_PAGE_SIDE_PX:
        raise UserError(f"--dpi {dpi:g} with --length-mm {length_mm:g}: a page of "
                        f"{side_px:.0f} px, more than {MAX_PAGE_SIDE_PX} px")
    out = Path(output)
    if out.suffix.lower() == ".pdf":
        pages = [marker_page(dictionary, i, length_mm, margin_mm, dpi, A4_MM) for i in ids]
        buffer = io.BytesIO()
        pages[0][0].save(
            buffer,
            "PDF",
            resolution=pages[0][1],
            save_all=True,
            append_images=[p for p, _ in pages[1:]],
        )
        atomic_write_bytes(out, buffer.getvalue())
        return [out]
    if out.suffix.lower() == ".png" and len(ids) == 1:
        targets = [out]
    elif out.suffix:
        raise UserError(f"{out}: expected a .pdf file, a .png file (one id) or a directory")
    else:
        targets = [out / f"{dictionary.name}_{i}.png" for i in ids]
    for marker_id, target in zip(ids, targets, strict=True):
        page, resolution = marker_page(dictionary, marker_id, length_mm, margin_mm, dpi)
        buffer = io.BytesIO()
        page.save(buffer, "PNG", dpi=(resolution, resolution))
        atomic_write_bytes(target, buffer.getvalue())
    return targets
