"""Parameters of the RoboEye pipeline, named and defaulted as in RoboEye's Table III.

Pixel thresholds that Table III gives relative to the image or ROI diagonal keep that meaning.
Where this implementation departs from a Table III default to meet its accuracy targets the
field says so (see docs/BENCHMARKS.md "vision_table1" for the measurements).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from roboeye.errors import UserError

EXTRACTION_METHODS = ("adaptth-moore", "canny-dfs")
REFINEMENT_METHODS = ("geometric", "rdp")
STATISTICS = ("gaussian", "mean", "median")


@dataclass(frozen=True)
class RoboEyeParams:
    """Every knob of the pipeline (Table III names; lengths in px unless noted)."""

    # ROI extraction (III-A)
    roi_extraction_method: str = "adaptth-moore"
    adaptth_sensitivity: float = 0.7
    adaptth_statistic: str = "gaussian"
    #: (rows, cols) of the neighbourhood; None = Matlab's default 2 * floor(size / 16) + 1,
    #: which is Table III's [135 241] on a 1080p image.
    adaptth_neighborhood: tuple[int, int] | None = None
    #: Also threshold with a neighbourhood this many times smaller and trace both (0 = off):
    #: markers whose white margin is thin (a tag on a cube's face, seen at a grazing angle)
    #: merge with their surroundings under the large window alone.
    adaptth_small_window_ratio: float = 0.5
    canny_th_low: float = 0.01  # fraction of the largest gradient magnitude, as Matlab
    canny_th_high: float = 0.10
    #: Candidate search on an image downscaled by this factor (None = 2 for images of
    #: 1280 px width or more, else 1). Matching and corners always use full resolution.
    search_downscale: int | None = None
    # ROI refinement (III-B)
    roi_refinement_method: str = "geometric"
    roi_size_th: int = 50  # min contour points (at full resolution)
    rdp_th: float = 0.2  # x diag(ROI bounding box)
    roi_sum_angles_tol: float = 10.0  # deg
    roi_parallelism_tol: float = 10.0  # deg
    #: Table III: 1/100 (22 px at 1080p, where the benchmark's smallest sides are 23 px);
    #: 1/150 keeps markers down to 15 px at 1080p and 6 px on 800 x 533 photos, and still
    #: drops the dark blobs of 13 px letters that can spell a mostly black code.
    roi_side_th_low: float = 1 / 150  # x diag(image)
    roi_side_th_high: float = 1 / 5  # x diag(image)
    #: Table III: 20 / 160; 15 / 165 keeps tags seen at grazing angles (real photos).
    roi_angle_th_low: float = 15.0  # deg
    roi_angle_th_high: float = 165.0  # deg
    # ROI matching (III-C)
    roi_bb_padding: int = 2
    roi_h_side: int = 80
    roi_hamming_th: int = 2
    #: Like OpenCV's errorCorrectionRate: at most this fraction of the dictionary's
    #: correction capacity is used (DICT_4X4_50 corrects 1 bit: here 0; tag36h11: 2 of 5).
    #: A random 4x4 pattern is within 1 bit of one of DICT_4X4_50's 200 rotated codes 5 % of
    #: the time, so correcting it would report marker-like prints as markers. None: no cap.
    roi_error_correction_rate: float | None = 0.6
    roi_border_errors_max: float = 0.1  # fraction of border cells read white
    roi_min_contrast: float = 20.0  # grey levels between the two Otsu classes
    roi_mixed_cells_max: float = 0.1  # fraction of cells whose samples disagree (> 25 %)
    # Sub-pixel corners and pose (beyond the paper)
    subpixel: bool = True
    lm_iterations: int = 20
    #: In a stream, the other planar solution replaces the best one when it is closer to the
    #: previous pose and its reprojection error is below ratio x the best one's.
    ambiguity_ratio: float = 3.0

    def __post_init__(self) -> None:
        _check_choice("roi_extraction_method", self.roi_extraction_method, EXTRACTION_METHODS)
        _check_choice("roi_refinement_method", self.roi_refinement_method, REFINEMENT_METHODS)
        _check_choice("adaptth_statistic", self.adaptth_statistic, STATISTICS)
        if not 0.0 <= self.adaptth_sensitivity <= 1.0:
            raise UserError(f"adaptth_sensitivity {self.adaptth_sensitivity}: expected 0..1")

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> RoboEyeParams:
        """Params with some fields overridden; unknown names are a UserError."""
        known = {f.name for f in fields(cls)}
        unknown = set(kwargs) - known
        if unknown:
            raise UserError(f"unknown detector parameter(s): {', '.join(sorted(unknown))}")
        return replace(cls(), **kwargs)


#: RoboEye's Table III exactly, for comparison: `MarkerDetector(dictionary, **TABLE_III)`
#: (the paper's thresholds, one adaptive-threshold window, Hamming distance 2 whatever the
#: dictionary, no uniformity check and no sub-pixel corners).
TABLE_III: dict[str, Any] = {
    "roi_side_th_low": 1 / 100,
    "roi_angle_th_low": 20.0,
    "roi_angle_th_high": 160.0,
    "adaptth_small_window_ratio": 0.0,
    "roi_error_correction_rate": None,
    "roi_mixed_cells_max": 1.0,
    "subpixel": False,
}


def _check_choice(field_name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise UserError(f"{field_name} {value!r}: expected one of {', '.join(choices)}")
