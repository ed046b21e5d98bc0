"""Printable markers at a physical size: PNG files (with DPI) or a PDF of A4 pages with the
markers tiled (as many per page as fit, each with its caption; one too large is an error).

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
#: What most printers cannot print at the page's edge, and the room for a caption.
PAGE_BORDER_MM = 8.0
CAPTION_MM = 6.0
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


def _marker_pixels(dictionary: Dictionary, marker_id: int, length_mm: float, dpi: float
                   ) -> tuple[Image.Image, float]:
    """The marker with whole pixels per cell, and the pixels per mm that make its black
    border's outer edge exactly `length_mm`."""
    cells = dictionary.marker_size + 2
    cell_px = max(1, round(length_mm / MM_PER_INCH * dpi / cells))
    marker = Image.fromarray(dictionary.marker_image(marker_id, cell_px))
    return marker, cells * cell_px / length_mm


def marker_page(
    dictionary: Dictionary, marker_id: int, length_mm: float, margin_mm: float, dpi: float,
) -> tuple[Image.Image, float]:
    """The marker with a white margin (a PNG), and the exact resolution (dots per inch)."""
    marker, px_per_mm = _marker_pixels(dictionary, marker_id, length_mm, dpi)
    side = round((length_mm + 2 * margin_mm) * px_per_mm)
    page = Image.new("L", (side, side), 255)
    page.paste(marker, ((side - marker.width) // 2, (side - marker.height) // 2))
    return page, px_per_mm * MM_PER_INCH


def sheet_grid(length_mm: float, gap_mm: float, page_mm: tuple[float, float] = A4_MM
               ) -> tuple[int, int]:
    """(columns, rows) of markers per page: each tile is the marker, its caption below and
    `gap_mm` around, inside the page's unprintable border. A marker that does not fit a page
    is a UserError (a cropped marker gives a wrong pose)."""
    tile_w = length_mm + 2 * gap_mm
    tile_h = length_mm + CAPTION_MM + 2 * gap_mm
    usable = (page_mm[0] - 2 * PAGE_BORDER_MM, page_mm[1] - 2 * PAGE_BORDER_MM)
    cols, rows = int(usable[0] // tile_w), int(usable[1] // tile_h)
    if cols < 1 or rows < 1:
        largest = min(usable[0] - 2 * gap_mm, usable[1] - CAPTION_MM - 2 * gap_mm)
        raise UserError(
            f"--length-mm {length_mm:g}: a marker that large does not fit on an A4 page "
            f"(at most {largest:g} mm with --margin-mm {gap_mm:g}); print a PNG (--output "
            "FILE.png) at that size instead"
        )
    return cols, rows


def marker_sheets(
    dictionary: Dictionary, ids: Sequence[int], length_mm: float, gap_mm: float, dpi: float,
    page_mm: tuple[float, float] = A4_MM,
) -> list[tuple[Image.Image, float]]:
    """A4 pages with the markers tiled row by row, each captioned, and their resolution."""
    cols, rows = sheet_grid(length_mm, gap_mm, page_mm)
    px_per_mm = _marker_pixels(dictionary, ids[0], length_mm, dpi)[1]
    size = (round(page_mm[0] * px_per_mm), round(page_mm[1] * px_per_mm))
    tile_w = length_mm + 2 * gap_mm
    tile_h = length_mm + CAPTION_MM + 2 * gap_mm
    # The grid centred on the page.
    x0_mm = (page_mm[0] - cols * tile_w) / 2 + gap_mm
    y0_mm = (page_mm[1] - rows * tile_h) / 2 + gap_mm
    pages = []
    per_page = cols * rows
    for first in range(0, len(ids), per_page):
        page = Image.new("L", size, 255)
        draw = ImageDraw.Draw(page)
        for slot, marker_id in enumerate(ids[first:first + per_page]):
            row, col = divmod(slot, cols)
            marker, _ = _marker_pixels(dictionary, marker_id, length_mm, dpi)
            x = round((x0_mm + col * tile_w) * px_per_mm)
            y = round((y0_mm + row * tile_h) * px_per_mm)
            page.paste(marker, (x, y))
            caption = f"{dictionary.name} id {marker_id}  {length_mm:g} mm"
            draw.text((x, y + marker.height + round(1.5 * px_per_mm)), caption, fill=0,
                      font_size=max(8, round(2.5 * px_per_mm)))
        pages.append((page, px_per_mm * MM_PER_INCH))
    return pages


def write_markers(
    dictionary: Dictionary,
    ids: Sequence[int],
    length_mm: float,
    output: str | os.PathLike[str],
    margin_mm: float = 5.0,
    dpi: float = 300.0,
) -> list[Path]:
    """A PDF (A4 pages, markers tiled, `margin_mm` around each) if `output` ends in .pdf;
    else PNGs: `output` itself for one id ending in .png, or DICT_<id>.png files in the
    directory `output`."""
    if length_mm <= 0 or margin_mm < 0 or dpi <= 0:
        raise UserError("--length-mm and --dpi must be positive, --margin-mm not negative")
    side_px = max(A4_MM[1], length_mm + 2 * margin_mm) / MM_PER_INCH * dpi
    if side_px > MAX_PAGE_SIDE_PX:
        raise UserError(f"--dpi {dpi:g} with --length-mm {length_mm:g}: a page of "
                        f"{side_px:.0f} px, more than {MAX_PAGE_SIDE_PX} px")
    out = Path(output)
    if out.suffix.lower() == ".pdf":
        pages = marker_sheets(dictionary, ids, length_mm, margin_mm, dpi)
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
