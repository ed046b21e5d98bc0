"""Scene renderer: exact ray casting of printed planes and prisms on a textured table.

Every pixel is a bundle of rays through the camera's real distortion model (the camera's
undistortion, cached per camera as a map of normalised coordinates at pixel centres and
interpolated bilinearly, which is exact to ~1e-4 px for webcam lenses). Rays are intersected
with the table plane, every textured plane and every prism; the nearest hit wins.

Anti-aliasing without bias: the table, whose texture is smooth, is sampled on a regular
`table_supersample` grid with bilinear texture lookups and box-averaged. Planes and prisms
are first cast at pixel centres; pixels whose 3x3 neighbourhood is uniform (same object,
same colour) take that colour, which is exact for straight edges; every other pixel is
re-cast with `supersample`^2 multi-jittered rays covering the pixel's square (OpenCV
convention: the centre of pixel (u, v) is (u, v), its area [u-0.5, u+0.5] x [v-0.5, v+0.5])
and box-averaged, so an edge's rendered 50 % crossing is where the geometry puts it.

Frames: `T_a_b` maps b to a. Plane frame: centre, x right, y up, z out of the printed face.
Prism frame: on the bottom face, z up along the extrusion. World: the table is z = 0.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from roboeye.camera_model import CameraModel
from roboeye.errors import UserError
from roboeye.geometry import invert_transform, make_transform, transform_points
from roboeye.sim import textures

Array = NDArray[np.float64]

#: Planes lying on a surface (a marker on a block top, a sheet on the table) win depth ties
#: within this relative depth, so coplanar prints never z-fight with what they lie on.
COPLANAR_TOLERANCE = 1e-6
#: A pixel whose centre colour differs from a neighbour's by more than this is re-sampled.
UNIFORM_TOLERANCE = 0.5 / 255.0
#: Rays per chunk in the supersampling pass (bounds memory on huge edge sets).
CHUNK_RAYS = 400_000
BACK_FACE_REFLECTANCE = 0.9


# --- scene description -------------------------------------------------------------------


@dataclass
class TexturedPlane:
    """A flat printed thing: marker, checkerboard, ChArUco board (texture row 0 = +y edge)."""

    texture: np.ndarray
    width_m: float
    height_m: float
    T_world_plane: np.ndarray


@dataclass
class Prism:
    """A block: vertical extrusion of a simple polygon (counter-clockwise, may be concave).

    `top_texture.T_world_plane` is read relative to the top face centre, the point
    (0, 0, height_m) of the prism frame (the print lies on the top face, facing up).
    """

    polygon_m: np.ndarray
    height_m: float
    T_world_prism: np.ndarray
    colour_bgr: tuple[int, int, int]
    top_texture: TexturedPlane | None = None


@dataclass
class Lighting:
    """Scene light: global gain, per-channel colour temperature, one directional light.

    Lambertian: reflectance * (ambient + (1 - ambient) * max(0, n . l)), with l the unit
    direction from the surface towards the light.
    """

    brightness: float = 1.0
    colour_temperature_gain_bgr: tuple[float, float, float] = (1.0, 1.0, 1.0)
    light_dir_world: tuple[float, float, float] = (0.3, -0.4, 1.0)
    ambient: float = 0.55

    def shade(self, normals_world: ArrayLike) -> np.ndarray:
        """Shading factors (N,) for unit normals (N, 3) in the world frame."""
        light = np.asarray(self.light_dir_world, dtype=float)
        light = light / np.linalg.norm(light)
        cosine = np.clip(np.asarray(normals_world, dtype=float) @ light, 0.0, None)
        return self.ambient + (1.0 - self.ambient) * cosine


@dataclass
class Effects:
    """Camera effects, applied in this order: exposure, vignetting, blur, levels, noise, JPEG.

    Levels map reflectance 0 -> black_level and 1 -> white_level (8-bit values); noise_std is
    in 8-bit values; vignetting is the fractional darkening at the image corner (radial,
    quadratic from the principal point).
    """

    blur_sigma_px: float = 0.0
    noise_std: float = 0.0
    exposure: float = 1.0
    vignetting: float = 0.0
    jpeg_quality: int | None = None
    black_level: float = 0.0
    white_level: float = 255.0


@dataclass
class Table:
    """The ground plane z = 0: a texture (row 0 = +y) centred at `centre_xy_m`; beyond its
    edges the plane is the floor colour. `distractors_xy_m`: centres of the marker-like prints.
    """

    @property
    def size_m(self) -> tuple[float, float]:
        return (self.texture.shape[1] * self.texel_m, self.texture.shape[0] * self.texel_m)

    texture: np.ndarray
    texel_m: float
    centre_xy_m: tuple[float, float] = (0.0, 0.0)
    distractors_xy_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    distractor_kinds: tuple[str, ...] = ()
    floor_bgr: tuple[int, int, int] = (62, 66, 70)


@functools.lru_cache(maxsize=8)
def make_table(
    seed: int = 0,
    size_m: tuple[float, float] = (1.6, 1.2),
    texel_m: float = 0.0005,
    distractor_dictionary: str | None = None,
    n_distractors: int = 0,
    distractor_size_range_m: tuple[float, float] = (0.025, 0.05),
) -> Table:
    """A seeded wood table, optionally with marker-like prints that are not in the dictionary.

    Cached: the same arguments return the same (read-only) Table.
    """
    rng = np.random.default_rng(seed)
    width_px, height_px = round(size_m[0] / texel_m), round(size_m[1] / texel_m)
    texture = textures.wood_texture(rng, height_px, width_px)
    centres, kinds = [], []
    if n_distractors:
        dictionary = textures.aruco_dictionary(distractor_dictionary or "DICT_4X4_50")
        placed: list[tuple[float, float, int]] = []
        for i in range(n_distractors):
            kind = textures.DISTRACTOR_KINDS[i % len(textures.DISTRACTOR_KINDS)]
            size_px = round(rng.uniform(*distractor_size_range_m) / texel_m * 1.5)
            for _ in range(50):  # rejection sampling: prints do not overlap
                centre = rng.uniform([size_px, size_px], [width_px - size_px, height_px - size_px])
                if all(np.hypot(centre[0] - x, centre[1] - y) > 0.75 * (size_px + s) for x, y, s
                       in placed):
                    break
            else:
                continue
            placed.append((centre[0], centre[1], size_px))
            patch = textures.distractor_patch(rng, kind, dictionary, size_px)
            angle = rng.uniform(0, 2 * np.pi)
            textures.paste_rotated(texture, patch, (centre[0], centre[1]), angle)
            x_m = (centre[0] + 0.5) * texel_m - size_m[0] / 2
            y_m = size_m[1] / 2 - (centre[1] + 0.5) * texel_m
            centres.append((x_m, y_m))
            kinds.append(kind)
    texture.setflags(write=False)
    return Table(texture, texel_m, (0.0, 0.0), np.array(centres).reshape(-1, 2), tuple(kinds))


@dataclass
class Scene:
    planes: list[TexturedPlane] = field(default_factory=list)
    prisms: list[Prism] = field(default_factory=list)
    table: Table | None = field(default_factory=make_table)
    lighting: Lighting = field(default_factory=Lighting)
    background_bgr: tuple[int, int, int] = (96, 96, 96)


@dataclass
class RenderedImage:
    """`image` HxWx3 BGR uint8; `depth_m` HxW camera-frame z at pixel centres (inf where no
    surface); `labels` HxW int32 at pixel centres: -1 nothing, 0 table, 1 + i scene.prisms[i],
    1 + len(prisms) + j scene.planes[j], then the prisms' top textures in prism order."""

    image: np.ndarray
    depth_m: np.ndarray
    labels: np.ndarray


# --- planes for printed targets ----------------------------------------------------------


def marker_plane(
    dictionary_name: str, marker_id: int, length_m: float, T_world_marker: ArrayLike,
    white_margin_m: float | None = None,
) -> TexturedPlane:
    """An ArUco/AprilTag print: `length_m` is the black square's outer edge (as OpenCV);
    the white margin defaults to one cell."""
    dictionary = textures.aruco_dictionary(dictionary_name)
    cells = textures.marker_bits(dictionary, marker_id)
    cell_m = length_m / cells.shape[0]
    margin_cells = 1.0 if white_margin_m is None else white_margin_m / cell_m
    texture, used = textures.add_margin(cells, margin_cells)
    side_m = (cells.shape[0] + 2.0 * used) * cell_m
    return TexturedPlane(texture, side_m, side_m, np.asarray(T_world_marker, dtype=float))


def marker_corners_world(length_m: float, T_world_marker: ArrayLike) -> Array:
    """The black square's corners (4, 3) in the world: TL, TR, BR, BL (marker x right, y up)."""
    h = length_m / 2.0
    corners = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    return transform_points(T_world_marker, corners)


def checkerboard_plane(
    inner_cols: int, inner_rows: int, square_m: float, T_world_board: ArrayLike
) -> TexturedPlane:
    """A checkerboard with inner_cols x inner_rows inner corners and a one-square margin."""
    texture = textures.checkerboard_texture(inner_cols, inner_rows)
    return TexturedPlane(
        texture, texture.shape[1] * square_m, texture.shape[0] * square_m,
        np.asarray(T_world_board, dtype=float),
    )


def checkerboard_corners_world(
    inner_cols: int, inner_rows: int, square_m: float, T_world_board: ArrayLike
) -> Array:
    """Inner corners (N, 3), row by row from the top-left (-x, +y) one, left to right."""
    j, i = np.meshgrid(np.arange(inner_cols), np.arange(inner_rows))
    x = (j.ravel() - (inner_cols - 1) / 2.0) * square_m
    y = ((inner_rows - 1) / 2.0 - i.ravel()) * square_m
    return transform_points(T_world_board, np.column_stack([x, y, np.zeros_like(x)]))


def charuco_plane(
    squares_x: int, squares_y: int, square_m: float, marker_m: float, dictionary_name: str,
    T_world_board: ArrayLike, margin_m: float | None = None,
) -> TexturedPlane:
    """A ChArUco board laid out exactly as cv2.aruco.CharucoBoard, with a white margin
    (default half a square). The plane frame is the board centre, x right, y up."""
    layout = textures.charuco_texture(
        squares_x, squares_y, square_m, marker_m, dictionary_name,
        square_m / 2.0 if margin_m is None else margin_m,
    )
    return TexturedPlane(
        layout.texture, layout.width_m, layout.height_m, np.asarray(T_world_board, dtype=float)
    )


def charuco_board_to_plane(squares_x: int, squares_y: int, square_m: float) -> Array:
    """T_plane_board: OpenCV's ChArUco board frame (top-left corner, y down, z into the
    board) in the plane frame of `charuco_plane`."""
    R = np.diag([1.0, -1.0, -1.0])
    return make_transform(R, [-squares_x * square_m / 2.0, squares_y * square_m / 2.0, 0.0])


def charuco_corners_world(
    squares_x: int, squares_y: int, square_m: float, T_world_board: ArrayLike
) -> Array:
    """Chessboard corners (N, 3) in the world, indexed by OpenCV's ChArUco corner id."""
    j, i = np.meshgrid(np.arange(1, squares_x), np.arange(1, squares_y))
    board = np.column_stack([j.ravel() * square_m, i.ravel() * square_m, np.zeros(j.size)])
    T = np.asarray(T_world_board, dtype=float) @ charuco_board_to_plane(
        squares_x, squares_y, square_m
    )
    return transform_points(T, board)


def project_world_points(
    camera: CameraModel, T_cam_world: ArrayLike, points_world: ArrayLike
) -> Array:
    """Pixels (N, 2) of world points (N, 3), with the camera's distortion."""
    points = np.asarray(points_world, dtype=float).reshape(-1, 3)
    return camera.project_points(transform_points(T_cam_world, points))


# --- blocks --------------------------------------------------------------------------------


def box_prism(size_xyz_m: ArrayLike, T_world_box: ArrayLike, colour_bgr: tuple[int, int, int],
              top_texture: TexturedPlane | None = None) -> Prism:
    """A cuboid (sx, sy, sz); its frame is the bottom face centre, z up."""
    sx, sy, sz = (float(v) for v in np.asarray(size_xyz_m, dtype=float).reshape(3))
    polygon = np.array([[-sx, -sy], [sx, -sy], [sx, sy], [-sx, sy]]) / 2.0
    return Prism(polygon, sz, np.asarray(T_world_box, dtype=float), colour_bgr, top_texture)


def cylinder_prism(radius_m: float, height_m: float, T_world_prism: ArrayLike,
                   colour_bgr: tuple[int, int, int], segments: int = 48,
                   top_texture: TexturedPlane | None = None) -> Prism:
    """An upright cylinder as a regular polygon of `segments` sides (flat-shaded facets)."""
    a = np.arange(segments) * (2.0 * np.pi / segments)
    polygon = radius_m * np.column_stack([np.cos(a), np.sin(a)])
    return Prism(polygon, height_m, np.asarray(T_world_prism, dtype=float), colour_bgr,
                 top_texture)


def triangle_prism(side_m: float, height_m: float, T_world_prism: ArrayLike,
                   colour_bgr: tuple[int, int, int],
                   top_texture: TexturedPlane | None = None) -> Prism:
    """An equilateral triangular prism, centroid at the frame origin, one vertex on +y."""
    a = np.pi / 2.0 + np.arange(3) * (2.0 * np.pi / 3.0)
    polygon = side_m / np.sqrt(3.0) * np.column_stack([np.cos(a), np.sin(a)])
    return Prism(polygon, height_m, np.asarray(T_world_prism, dtype=float), colour_bgr,
                 top_texture)


def arch_prism(width_m: float, depth_m: float, height_m: float, T_world_prism: ArrayLike,
               colour_bgr: tuple[int, int, int], notch_radius_m: float | None = None,
               segments: int = 24) -> Prism:
    """A width x depth block with a half-disc notch cut into its -y side (a concave top
    view, like Armlab's arch blocks seen from above). The frame is the box centre."""
    r = width_m / 4.0 if notch_radius_m is None else notch_radius_m
    if not 0 < r < min(width_m / 2.0, depth_m):
        raise UserError(f"arch_prism: notch_radius_m {r} must be in (0, min(width/2, depth))")
    w, d = width_m / 2.0, depth_m / 2.0
    a = np.linspace(np.pi, 0.0, segments + 1)  # notch from (-r, -d) over the top to (r, -d)
    notch = np.column_stack([r * np.cos(a), -d + r * np.sin(a)])
    polygon = np.vstack([[[w, -d], [w, d], [-w, d], [-w, -d]], notch])  # counter-clockwise
    return Prism(polygon, height_m, np.asarray(T_world_prism, dtype=float), colour_bgr)


# --- camera rays ---------------------------------------------------------------------------


@functools.lru_cache(maxsize=4)
def _centre_map(camera_key: tuple) -> np.ndarray:
    """Normalised coordinates (H+2, W+2, 2) at pixel centres -1..W, -1..H (one-pixel border)."""
    camera = _camera_from_key(camera_key)
    u, v = np.meshgrid(
        np.arange(-1, camera.width + 1, dtype=float), np.arange(-1, camera.height + 1, dtype=float)
    )
    xy = camera.undistort_to_normalized(np.column_stack([u.ravel(), v.ravel()]))
    return xy.reshape(camera.height + 2, camera.width + 2, 2)


def _camera_key(camera: CameraModel) -> tuple:
    return (
        camera.width, camera.height, tuple(camera.K.ravel()), tuple(camera.dist.ravel()),
        camera.distortion_model,
    )


def _camera_from_key(key: tuple) -> CameraModel:
    width, height, K, dist, model = key
    return CameraModel(width, height, np.reshape(K, (3, 3)), np.asarray(dist), model)


def _interpolate_rays(centre_map: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple:
    """Bilinear normalised coordinates at sub-pixel positions u, v in [-0.5, W-0.5]."""
    gu, gv = u + 1.0, v + 1.0
    iu = np.clip(np.floor(gu).astype(np.intp), 0, centre_map.shape[1] - 2)
    iv = np.clip(np.floor(gv).astype(np.intp), 0, centre_map.shape[0] - 2)
    fu, fv = (gu - iu)[..., None], (gv - iv)[..., None]
    top = centre_map[iv, iu] * (1.0 - fu) + centre_map[iv, iu + 1] * fu
    bottom = centre_map[iv + 1, iu] * (1.0 - fu) + centre_map[iv + 1, iu + 1] * fu
    xy = top * (1.0 - fv) + bottom * fv
    return xy[..., 0], xy[..., 1]


@functools.lru_cache(maxsize=4)
def _grid_map(camera_key: tuple, s: int) -> np.ndarray:
    """float32 normalised coordinates (H*s, W*s, 2) on the regular s x s grid of each pixel.

    cv2.resize's linear mode samples its source at (a + 0.5) / s - 0.5, which is exactly the
    sub-pixel grid; resizing the map with its one-pixel border and cropping s samples off
    each side keeps the interpolation bilinear up to the image edge.
    """
    centre = _centre_map(camera_key).astype(np.float32)
    rows, cols = centre.shape[:2]
    grid = cv2.resize(centre, (cols * s, rows * s), interpolation=cv2.INTER_LINEAR)
    return np.ascontiguousarray(grid[s:-s, s:-s])


# --- casters: one per surface --------------------------------------------------------------


class _Caster:
    """A surface in camera-relative form: `cast` gives depth (inf on a miss) and colour."""

    label: int
    coplanar_wins: bool = False
    smooth: bool = False  # a photo-like texture: no supersampling for colour changes
    bbox: tuple[int, int, int, int]  # u0, v0, u1, v1 (inclusive-exclusive) in pixels

    def cast(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


def _ray_in_frame(T_obj_cam: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple:
    """Origin (3,) and direction components of the rays (x, y, 1) in an object frame."""
    R, o = T_obj_cam[:3, :3], T_obj_cam[:3, 3]
    dx = R[0, 0] * x + R[0, 1] * y + R[0, 2]
    dy = R[1, 0] * x + R[1, 1] * y + R[1, 2]
    dz = R[2, 0] * x + R[2, 1] * y + R[2, 2]
    return o, dx, dy, dz


def _bbox(camera: CameraModel, T_cam_obj: np.ndarray, outline_obj: np.ndarray, radius_max2: float
          ) -> tuple[int, int, int, int]:
    """Pixel box covering a convex outline (densely sampled), or the whole image when the
    outline leaves the field of view (where the distortion polynomial is meaningless)."""
    full = (0, 0, camera.width, camera.height)
    p = transform_points(T_cam_obj, outline_obj)
    if np.any(p[:, 2] <= 1e-6):
        return full
    xy = p[:, :2] / p[:, 2:]
    if np.any((xy**2).sum(axis=1) > radius_max2):
        return full
    uv = camera.project_points(p)
    margin = 2
    u0, v0 = np.floor(uv.min(axis=0)).astype(int) - margin
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + margin + 1
    return (
        int(np.clip(u0, 0, camera.width)), int(np.clip(v0, 0, camera.height)),
        int(np.clip(u1, 0, camera.width)), int(np.clip(v1, 0, camera.height)),
    )


def _densify(polyline: np.ndarray, per_edge: int = 12) -> np.ndarray:
    """Points along the closed polyline's edges (so curved projected edges stay inside)."""
    a, b = polyline, np.roll(polyline, -1, axis=0)
    f = np.linspace(0.0, 1.0, per_edge, endpoint=False)[None, :, None]
    return (a[:, None] + (b - a)[:, None] * f).reshape(-1, polyline.shape[1])


#: A texture with more distinct values than this (in a subsample) is a photo-like "smooth"
#: texture: sampled bilinearly and not supersampled inside (its colours vary everywhere).
PRINT_MAX_LEVELS = 16


def _bilinear(texture: np.ndarray, cols: np.ndarray, rows: np.ndarray, border_value=(0, 0, 0)
              ) -> np.ndarray:
    """uint8 values (N, 3) of a BGR texture at texel coordinates (N,) (centre convention)."""
    n = len(cols)
    width = 4096  # cv2.remap wants a 2D map shorter than 32767 each way
    maps = np.zeros((-(-n // width) * width, 2), np.float32)
    maps[:n, 0], maps[:n, 1] = cols, rows
    if n == 0:
        return np.zeros((0, 3), np.uint8)
    out = cv2.remap(texture, maps.reshape(-1, width, 2), None, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=border_value)
    return out.reshape(-1, 3)[:n]


class _PlaneCaster(_Caster):
    coplanar_wins = True

    def __init__(self, plane: TexturedPlane, T_world_plane: np.ndarray, label: int,
                 T_cam_world: np.ndarray, lighting: Lighting) -> None:
        T_cam_plane = T_cam_world @ T_world_plane
        self.T_plane_cam = invert_transform(T_cam_plane)
        self.T_cam_plane = T_cam_plane
        self.label = label
        self.half = (plane.width_m / 2.0, plane.height_m / 2.0)
        tex = plane.texture
        tex = np.repeat(tex[..., None], 3, axis=2) if tex.ndim == 2 else tex
        step = (max(1, tex.shape[0] // 64), max(1, tex.shape[1] // 64))
        self.smooth = len(np.unique(tex[:: step[0], :: step[1]])) > PRINT_MAX_LEVELS
        self.texture = np.ascontiguousarray(tex, dtype=np.uint8)
        normal = T_world_plane[:3, 2]
        front = self.T_plane_cam[2, 3] > 0.0
        self.front = front
        self.shade = float(lighting.shade((normal if front else -normal)[None])[0])

    def outline(self) -> np.ndarray:
        w, h = self.half
        return _densify(np.array([[-w, -h, 0.0], [w, -h, 0.0], [w, h, 0.0], [-w, h, 0.0]]))

    def cast(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Printed textures by nearest texel (exact edges under supersampling), smooth ones
        bilinearly."""
        o, dx, dy, dz = _ray_in_frame(self.T_plane_cam, x, y)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -o[2] / dz
        px, py = o[0] + t * dx, o[1] + t * dy
        w, h = self.half
        hit = (t > 0.0) & (np.abs(px) <= w) & (np.abs(py) <= h)
        depth = np.where(hit, t, np.inf)
        colour = np.zeros((*x.shape, 3), np.float32)
        if not self.front:
            colour[hit] = BACK_FACE_REFLECTANCE * self.shade
            return depth, colour
        rows, cols = self.texture.shape[:2]
        c = (px[hit] + w) / (2.0 * w) * cols
        r = (h - py[hit]) / (2.0 * h) * rows
        if self.smooth:
            values = _bilinear(self.texture, c - 0.5, r - 0.5)
        else:
            ci = np.clip(c.astype(np.intp), 0, cols - 1)  # c, r >= 0: truncation = floor
            ri = np.clip(r.astype(np.intp), 0, rows - 1)
            values = self.texture[ri, ci]
        colour[hit] = values * np.float32(self.shade / 255.0)
        return depth, colour


class _PrismCaster(_Caster):
    def __init__(self, prism: Prism, label: int, T_cam_world: np.ndarray, lighting: Lighting
                 ) -> None:
        poly = np.asarray(prism.polygon_m, dtype=float).reshape(-1, 2)
        if len(poly) < 3 or prism.height_m <= 0:
            raise UserError("prism: expected a polygon of >= 3 vertices and height_m > 0")
        area2 = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
        if area2 < 0:  # clockwise: reverse, so outward side normals are (ey, -ex)
            poly = poly[::-1]
        self.poly, self.h = poly, float(prism.height_m)
        T_cam_prism = T_cam_world @ prism.T_world_prism
        self.T_cam_prism = T_cam_prism
        self.T_prism_cam = invert_transform(T_cam_prism)
        self.label = label
        edges = np.roll(poly, -1, axis=0) - poly
        self.edges = edges
        turns = edges[:, 0] * np.roll(edges[:, 1], -1) - edges[:, 1] * np.roll(edges[:, 0], -1)
        self.convex = bool(np.all(turns >= -1e-15))
        side_normals = np.column_stack([edges[:, 1], -edges[:, 0], np.zeros(len(poly))])
        side_normals /= np.linalg.norm(side_normals, axis=1, keepdims=True)
        normals_local = np.vstack([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], side_normals])
        normals_world = normals_local @ prism.T_world_prism[:3, :3].T
        base = np.asarray(prism.colour_bgr, dtype=np.float32) / 255.0
        self.face_colours = (lighting.shade(normals_world)[:, None] * base).astype(np.float32)

    def outline(self) -> np.ndarray:
        ring = _densify(self.poly)
        return np.vstack([np.column_stack([ring, np.zeros(len(ring))]),
                          np.column_stack([ring, np.full(len(ring), self.h)])])

    def _inside(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """Point-in-polygon, vectorised: half-planes when convex, else even-odd crossings."""
        a, b = self.poly, np.roll(self.poly, -1, axis=0)
        if self.convex:
            inside = np.ones(px.shape, dtype=bool)
            for (ax, ay), (ex, ey) in zip(a, self.edges, strict=True):
                inside &= ex * (py - ay) - ey * (px - ax) >= 0.0
            return inside
        inside = np.zeros(px.shape, dtype=bool)
        for (ax, ay), (bx, by) in zip(a, b, strict=True):
            crosses = (ay > py) != (by > py)
            with np.errstate(divide="ignore", invalid="ignore"):
                x_cross = ax + (py - ay) * (bx - ax) / (by - ay)
            inside ^= crosses & (px < x_cross)
        return inside

    def cast(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest hit over the faces that face the camera (the others cannot be a closed
        solid's first hit)."""
        o, dx, dy, dz = _ray_in_frame(self.T_prism_cam, x, y)
        best = np.full(x.shape, np.inf)
        face = np.zeros(x.shape, dtype=np.intp)
        with np.errstate(divide="ignore", invalid="ignore"):
            for index, z_face in ((0, self.h), (1, 0.0)):
                if (o[2] - z_face) * (1.0 if index == 0 else -1.0) <= 0.0:
                    continue
                t = (z_face - o[2]) / dz
                ok = (t > 0.0) & (t < best)
                ok &= self._inside(o[0] + t * dx, o[1] + t * dy)
                best[ok] = t[ok]
                face[ok] = index
            for k, ((px0, py0), (ex, ey)) in enumerate(zip(self.poly, self.edges, strict=True)):
                nx, ny = ey, -ex
                if nx * (o[0] - px0) + ny * (o[1] - py0) <= 0.0:
                    continue
                t = (nx * (px0 - o[0]) + ny * (py0 - o[1])) / (nx * dx + ny * dy)
                s = ((o[0] - px0 + t * dx) * ex + (o[1] - py0 + t * dy) * ey) / (ex * ex + ey * ey)
                hz = o[2] + t * dz
                ok = (t > 0.0) & (t < best) & (s >= 0.0) & (s <= 1.0) & (hz >= 0) & (hz <= self.h)
                best[ok] = t[ok]
                face[ok] = 2 + k
        colour = self.face_colours[face]
        colour[~np.isfinite(best)] = 0.0
        return best, colour


class _TableSampler:
    """The table plane z = 0 through a homography from normalised coordinates to texels;
    beyond the table's edge the plane has the floor colour."""

    def __init__(self, table: Table, T_cam_world: np.ndarray, lighting: Lighting) -> None:
        G = T_cam_world[:3][:, [0, 1, 3]]  # (X, Y, 1) on z = 0 -> camera point
        G_inv = np.linalg.inv(G)
        rows, cols = table.texture.shape[:2]
        cx, cy = table.centre_xy_m
        to_texel = np.array([
            [1.0 / table.texel_m, 0.0, cols / 2.0 - 0.5 - cx / table.texel_m],
            [0.0, -1.0 / table.texel_m, rows / 2.0 - 0.5 + cy / table.texel_m],
            [0.0, 0.0, 1.0],
        ])
        self.M = to_texel @ G_inv  # normalised (x, y, 1) -> texel (c, r, 1) * (1 / depth)
        self.scale = np.float32(lighting.shade(np.array([[0.0, 0.0, 1.0]]))[0] / 255.0)
        tex = table.texture
        self.texture = np.repeat(tex[..., None], 3, axis=2) if tex.ndim == 2 else tex
        self.floor = tuple(float(c) for c in table.floor_bgr)

    def inverse_depth(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """1 / depth of the table along rays (x, y, 1); <= 0 where a ray misses it."""
        M = self.M
        return M[2, 0] * x + M[2, 1] * y + M[2, 2]

    def texels(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear uint8 texture values (..., 3) at rays xy (..., 2), ignoring misses."""
        shape = xy.shape[:-1]
        points = np.ascontiguousarray(xy, dtype=np.float32).reshape(-1, 1, 2)
        texel = cv2.perspectiveTransform(points, self.M)
        if xy.ndim == 3 and shape[0] < 32767 and shape[1] < 32767:  # an image-shaped grid
            return cv2.remap(self.texture, texel.reshape(*shape, 2), None, cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=self.floor)
        texel = texel.reshape(-1, 2)
        return _bilinear(self.texture, texel[:, 0], texel[:, 1], self.floor).reshape(*shape, 3)

    def sample(self, x: np.ndarray, y: np.ndarray, background: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """Depth (inf on a miss) and colour at rays (x, y, 1) of any shape."""
        w = self.inverse_depth(x, y)
        hit = w > 1e-9
        colour = self.texels(np.stack([x, y], axis=-1)).astype(np.float32) * self.scale
        colour[~hit] = background
        with np.errstate(divide="ignore"):
            depth = np.where(hit, 1.0 / np.where(hit, w, 1.0), np.inf)
        return depth, colour


def prism_depths(prisms: list[Prism], T_cam_world: ArrayLike, normalized_xy: ArrayLike
                 ) -> np.ndarray:
    """Nearest prism depth (camera z, inf on a miss) along rays (x, y, 1) of (N, 2)
    normalised coordinates: for occlusion checks of ground-truth points."""
    xy = np.asarray(normalized_xy, dtype=float).reshape(-1, 2)
    depth = np.full(len(xy), np.inf)
    T = np.asarray(T_cam_world, dtype=float)
    for prism in prisms:
        t, _ = _PrismCaster(prism, 0, T, Lighting()).cast(xy[:, 0], xy[:, 1])
        depth = np.minimum(depth, t)
    return depth


# --- rendering ------------------------------------------------------------------------------


def _casters(scene: Scene, camera: CameraModel, T_cam_world: np.ndarray, radius_max2: float
             ) -> list[_Caster]:
    casters: list[_Caster] = []
    label = 1
    for prism in scene.prisms:
        casters.append(_PrismCaster(prism, label, T_cam_world, scene.lighting))
        label += 1
    tops = []
    for plane in scene.planes:
        casters.append(_PlaneCaster(plane, plane.T_world_plane, label, T_cam_world,
                                    scene.lighting))
        label += 1
    for prism in scene.prisms:
        if prism.top_texture is not None:
            T_world_top = (
                prism.T_world_prism @ make_transform(np.eye(3), [0.0, 0.0, prism.height_m])
                @ prism.top_texture.T_world_plane
            )
            tops.append(_PlaneCaster(prism.top_texture, T_world_top, label, T_cam_world,
                                     scene.lighting))
            label += 1
    casters.extend(tops)
    for caster in casters:
        T_cam_obj = caster.T_cam_plane if isinstance(caster, _PlaneCaster) else caster.T_cam_prism
        caster.bbox = _bbox(camera, T_cam_obj, caster.outline(), radius_max2)
    return casters


def _closer(t_new: np.ndarray, t_best: np.ndarray, coplanar_wins: bool) -> np.ndarray:
    if coplanar_wins:
        return np.isfinite(t_new) & (t_new <= t_best * (1.0 + COPLANAR_TOLERANCE))
    return t_new < t_best


def _stratified_offsets(s: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """(count, s*s) sub-pixel offsets in [-0.5, 0.5): correlated multi-jittered samples
    (Kensler 2013), one per cell of an s x s grid and one per column and per row of the
    s^2 x s^2 fine grid, so an axis-aligned edge's coverage is exact to 1/s^2. The
    permutations and jitter are seeded, so renders are deterministic."""
    rng = np.random.default_rng(12345)
    perm_u = np.argsort(rng.random((count, s)), axis=1)  # fine column for each cell row j
    perm_v = np.argsort(rng.random((count, s)), axis=1)  # fine row for each cell column i
    j, i = np.meshgrid(np.arange(s), np.arange(s), indexing="ij")
    i, j = i.ravel(), j.ravel()
    ju, jv = rng.random((count, s * s)), rng.random((count, s * s))
    u = (i[None] + (perm_u[:, j] + ju) / s) / s - 0.5
    v = (j[None] + (perm_v[:, i] + jv) / s) / s - 0.5
    return u, v


def _centre_pass(casters, centre_xy, depth, labels, colour) -> None:
    """Nearest hit at pixel centres, object by object inside each one's pixel box."""
    for caster in casters:
        u0, v0, u1, v1 = caster.bbox
        if u1 <= u0 or v1 <= v0:
            continue
        x = centre_xy[v0 + 1 : v1 + 1, u0 + 1 : u1 + 1, 0]
        y = centre_xy[v0 + 1 : v1 + 1, u0 + 1 : u1 + 1, 1]
        t, c = caster.cast(x, y)
        win = _closer(t, depth[v0:v1, u0:u1], caster.coplanar_wins)
        depth[v0:v1, u0:u1][win] = t[win]
        labels[v0:v1, u0:u1][win] = caster.label
        colour[v0:v1, u0:u1][win] = c[win]


def _edge_pixels(labels: np.ndarray, colour: np.ndarray, casters: list[_Caster]) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood holds another surface, or another colour of a printed
    or flat-coloured object (the table and smooth textures are band-limited already)."""
    flagged = np.zeros(labels.shape, dtype=bool)
    _flag_differences(labels != 0, labels, None, flagged)
    H, W = labels.shape
    for caster in casters:
        if caster.smooth:
            continue
        u0, v0, u1, v1 = caster.bbox
        u0, v0, u1, v1 = max(u0 - 1, 0), max(v0 - 1, 0), min(u1 + 1, W), min(v1 + 1, H)
        if u1 - u0 < 2 or v1 - v0 < 2:
            continue
        window = (slice(v0, v1), slice(u0, u1))
        _flag_differences(
            labels[window] == caster.label, labels[window], colour[window], flagged[window]
        )
    return flagged


def _flag_differences(relevant: np.ndarray, labels: np.ndarray, colour: np.ndarray | None,
                      flagged: np.ndarray) -> None:
    """Flag (in place) both pixels of every 8-neighbour pair that differs in label (or in
    colour, when given) and where at least one of the pair is `relevant`."""
    H, W = labels.shape
    for dv, du in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = (slice(0, H - dv), slice(max(0, -du), W - max(0, du)))
        b = (slice(dv, H), slice(max(0, du), W - max(0, -du)))
        diff = labels[a] != labels[b]
        if colour is not None:
            diff |= np.abs(colour[a] - colour[b]).max(axis=-1) > UNIFORM_TOLERANCE
        diff &= relevant[a] | relevant[b]
        flagged[a] |= diff
        flagged[b] |= diff


def _local_rays(centre_map: np.ndarray, pixels_vu: np.ndarray, du: np.ndarray, dv: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Rays at sub-pixel offsets (du, dv) (K, n) of pixels (K, 2), from the pixel's centre
    ray and the map's central differences (first order: the map is smooth at pixel scale,
    the error is ~1e-5 px for webcam lenses)."""
    v, u = pixels_vu[:, 0] + 1, pixels_vu[:, 1] + 1
    centre = centre_map[v, u]
    d_du = (centre_map[v, u + 1] - centre_map[v, u - 1]) * 0.5
    d_dv = (centre_map[v + 1, u] - centre_map[v - 1, u]) * 0.5
    x = centre[:, 0:1] + d_du[:, 0:1] * du + d_dv[:, 0:1] * dv
    y = centre[:, 1:2] + d_du[:, 1:2] * du + d_dv[:, 1:2] * dv
    return x, y


def _groups(casters: list[_Caster], pixels_vu: np.ndarray) -> list[tuple[np.ndarray, list]]:
    """Edge pixels grouped by the first object box holding them, each group with the objects
    whose boxes meet the group's box (the only ones its rays can hit)."""
    owner = np.full(len(pixels_vu), len(casters))
    for k in range(len(casters) - 1, -1, -1):
        u0, v0, u1, v1 = casters[k].bbox
        inside = ((pixels_vu[:, 1] >= u0) & (pixels_vu[:, 1] < u1) & (pixels_vu[:, 0] >= v0)
                  & (pixels_vu[:, 0] < v1))
        owner[inside] = k
    groups = []
    for k in np.unique(owner):
        members = pixels_vu[owner == k]
        (v0, u0), (v1, u1) = members.min(axis=0), members.max(axis=0) + 1
        near = [c for c in casters
                if c.bbox[0] < u1 and c.bbox[2] > u0 and c.bbox[1] < v1 and c.bbox[3] > v0]
        groups.append((np.nonzero(owner == k)[0], near))
    return groups


def _supersample_pass(casters, table, centre_map, pixels_vu, s, background) -> np.ndarray:
    """Box-filtered colour (K, 3) of the given pixels from s*s multi-jittered rays each."""
    out = np.empty((len(pixels_vu), 3), np.float32)
    per_chunk = max(1, CHUNK_RAYS // (s * s))
    for members, near in _groups(casters, pixels_vu):
        for start in range(0, len(members), per_chunk):
            index = members[start : start + per_chunk]
            du, dv = _stratified_offsets(s, len(index))
            x, y = _local_rays(centre_map, pixels_vu[index], du, dv)
            if table is not None:
                best, colour = table.sample(x, y, background)
            else:
                best = np.full(x.shape, np.inf)
                colour = np.broadcast_to(background, (*x.shape, 3)).astype(np.float32)
            for caster in near:
                t, c = caster.cast(x, y)
                win = _closer(t, best, caster.coplanar_wins)
                best[win] = t[win]
                colour[win] = c[win]
            out[index] = colour.mean(axis=1)
    return out


def render(
    scene: Scene, camera: CameraModel, T_cam_world: ArrayLike, effects: Effects | None = None,
    rng: np.random.Generator | None = None, supersample: int = 8, table_supersample: int = 2,
) -> RenderedImage:
    """Ray-cast the scene through the camera (with its distortion), then apply the effects.

    `rng` drives the noise (default: a generator seeded with 0, so renders are repeatable).
    """
    if supersample < 1 or table_supersample < 1:
        raise UserError("supersample and table_supersample must be >= 1")
    effects = effects or Effects()
    T_cam_world = np.asarray(T_cam_world, dtype=float)
    key = _camera_key(camera)
    centre_map = _centre_map(key)
    border = np.concatenate([centre_map[0], centre_map[-1], centre_map[:, 0], centre_map[:, -1]])
    radius_max2 = float((border**2).sum(axis=1).max())
    H, W = camera.height, camera.width
    background = np.asarray(scene.background_bgr, np.float32) / 255.0
    table = None if scene.table is None else _TableSampler(scene.table, T_cam_world,
                                                           scene.lighting)

    # Table and background: regular supersampling grid, bilinear texture.
    if table is not None:
        inverse = table.inverse_depth(centre_map[..., 0], centre_map[..., 1])
        grid = _grid_map(key, table_supersample)
        grid_texels = table.texels(grid)
        if np.any(inverse <= 1e-9):  # the horizon is in view: sky where rays miss the table
            miss = table.inverse_depth(grid[..., 0], grid[..., 1]) <= 1e-9
            grid_texels[miss] = np.rint(background / table.scale).clip(0, 255)
        base = cv2.resize(grid_texels, (W, H), interpolation=cv2.INTER_AREA)
        base = base.astype(np.float32) * table.scale
        inverse = inverse[1:-1, 1:-1]
        hit = inverse > 1e-9
        depth = np.where(hit, 1.0 / np.where(hit, inverse, 1.0), np.inf)
        labels = np.where(hit, 0, -1).astype(np.int32)
    else:
        base = np.broadcast_to(background, (H, W, 3)).astype(np.float32)
        depth = np.full((H, W), np.inf)
        labels = np.full((H, W), -1, np.int32)
    casters = _casters(scene, camera, T_cam_world, radius_max2)
    colour = base.copy()
    _centre_pass(casters, centre_map, depth, labels, colour)
    if casters:
        pixels_vu = np.argwhere(_edge_pixels(labels, colour, casters))
        if len(pixels_vu):
            colour[pixels_vu[:, 0], pixels_vu[:, 1]] = _supersample_pass(
                casters, table, centre_map, pixels_vu, supersample, background
            )
    image = apply_effects(colour, camera, scene.lighting, effects, rng)
    return RenderedImage(image, depth, labels)


@functools.lru_cache(maxsize=4)
def _vignette(camera_key: tuple, strength: float) -> np.ndarray:
    """Radial falloff 1 - strength * (r / r_corner)^2 about the principal point (H, W)."""
    W, H, K = camera_key[0], camera_key[1], camera_key[2]
    cx, cy = K[2], K[5]
    r2_max = max(cx**2, (W - 1 - cx) ** 2) + max(cy**2, (H - 1 - cy) ** 2)
    u = ((np.arange(W) - cx) ** 2)[None, :]
    v = ((np.arange(H) - cy) ** 2)[:, None]
    return (1.0 - strength * (u + v) / r2_max).astype(np.float32)


@functools.lru_cache(maxsize=1)
def _normal_quantiles() -> np.ndarray:
    """The standard normal's quantiles at (k + 0.5) / 65536: 16 random bits -> a Gaussian."""
    from scipy.special import ndtri

    return ndtri((np.arange(65536) + 0.5) / 65536.0).astype(np.float32)


def gaussian_noise(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Standard normal float32 noise by inverse-CDF lookup of 16-bit uniforms (5x faster
    than rng.standard_normal on a 1080p frame; tails cut at 4.4 sigma)."""
    return _normal_quantiles()[rng.integers(0, 65536, size=shape, dtype=np.uint16)]


def apply_effects(
    radiance_bgr: np.ndarray, camera: CameraModel, lighting: Lighting, effects: Effects,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Lighting gains and camera effects on a float reflectance image -> uint8 BGR."""
    gain = np.asarray(lighting.colour_temperature_gain_bgr, np.float32) * np.float32(
        lighting.brightness * effects.exposure
    )
    image = radiance_bgr * gain
    if effects.vignetting:
        image *= _vignette(_camera_key(camera), float(effects.vignetting))[..., None]
    if effects.blur_sigma_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), effects.blur_sigma_px)
    span = float(effects.white_level - effects.black_level)
    if effects.noise_std > 0:
        rng = rng if rng is not None else np.random.default_rng(0)
        noise = gaussian_noise(rng, image.shape)
    else:
        noise = np.zeros_like(image)
    # span * image + noise_std * noise + black, rounded and saturated to uint8 in one pass.
    out = cv2.addWeighted(image, span, noise, float(effects.noise_std),
                          float(effects.black_level), dtype=cv2.CV_8U)
    if effects.jpeg_quality is not None:
        ok, data = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(effects.jpeg_quality)])
        if not ok:
            raise UserError(f"jpeg_quality {effects.jpeg_quality}: OpenCV could not encode")
        out = cv2.imdecode(data, cv2.IMREAD_COLOR)
    return out
