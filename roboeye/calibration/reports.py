"""The intrinsics report as a PNG: per-view error, corner coverage, distortion field."""

from __future__ import annotations

import io

import numpy as np

from roboeye.calibration.intrinsics import IntrinsicsResult


def intrinsics_report_png(result: IntrinsicsResult) -> bytes:
    """Render the three panels into PNG bytes (written by the caller, atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    camera = result.camera
    figure = Figure(figsize=(15, 4.6), dpi=100)
    errors_ax, coverage_ax, field_ax = figure.subplots(1, 3)

    names = [view.name for view in result.views]
    values = [view.rms_px if view.rms_px is not None else 0.0 for view in result.views]
    colours = ["tab:blue" if not view.rejected else "tab:red" for view in result.views]
    errors_ax.bar(range(len(names)), values, color=colours)
    errors_ax.axhline(result.rms_px, color="k", linestyle="--",
                      label=f"overall {result.rms_px:.3f} px")
    errors_ax.set_xticks(range(len(names)), names, rotation=70, fontsize=7)
    errors_ax.set_ylabel("RMS reprojection error (px)")
    errors_ax.set_title("Per view (red: rejected)")
    errors_ax.legend(fontsize=8)

    rows, cols = result.coverage_counts.shape
    coverage_ax.imshow(result.coverage_counts == 0, extent=(0, camera.width, camera.height, 0),
                       cmap="Reds", vmin=0, vmax=2, alpha=0.5, aspect="auto")
    for points in result.image_points_px.values():
        coverage_ax.plot(points[:, 0], points[:, 1], ".", markersize=2)
    for c in range(1, cols):
        coverage_ax.axvline(c * camera.width / cols, color="grey", linewidth=0.5)
    for r in range(1, rows):
        coverage_ax.axhline(r * camera.height / rows, color="grey", linewidth=0.5)
    coverage_ax.set_xlim(0, camera.width)
    coverage_ax.set_ylim(camera.height, 0)
    coverage_ax.set_title("Corner coverage (red cells: no corners)")

    u, v = np.meshgrid(np.linspace(0, camera.width - 1, 24), np.linspace(0, camera.height - 1, 14))
    distorted = np.column_stack([u.ravel(), v.ravel()])
    shift = distorted - camera.undistort_pixels(distorted)
    magnitude = np.linalg.norm(shift, axis=1).reshape(u.shape)
    contour = field_ax.contourf(u, v, magnitude, levels=12, cmap="viridis")
    field_ax.quiver(u, v, shift[:, 0].reshape(u.shape), shift[:, 1].reshape(u.shape),
                    color="w", angles="xy")
    figure.colorbar(contour, ax=field_ax, label="distortion (px)")
    field_ax.set_ylim(camera.height, 0)
    field_ax.set_title(f"Distortion field ({camera.distortion_model})")

    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return buffer.getvalue()
