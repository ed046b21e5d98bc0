"""The simulated table, placed by seed: fixed board markers, marker cubes, colour blocks and
the places they go (a box, a bin per marker id and per block colour).

Frames: the world frame is the board's (the frame of LAYOUT.toml, what re-localisation
recovers), z up on the table; the robot stands at `T_ROBOT_WORLD`, not at the world origin,
as on a real table. Objects are placed in the robot's reach (checked by planning a pick with
the robot profile's own IK) and in the fixed camera's view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from roboeye.camera_model import CameraModel
from roboeye.errors import UserError
from roboeye.geometry import invert_transform, look_at, make_transform, rot_z, transform_points
from roboeye.kinematics.grasp import plan_pick_place
from roboeye.profiles import ObjectProfile, RobotProfile
from roboeye.sim.render import renderer as R
from roboeye.sim.world.block_scenes import BLOCK_COLOURS_BGR, BLOCK_SIZES_M, footprint_polygon
from roboeye.sim.world.scenes import PAPER_THICKNESS_M

Array = NDArray[np.float64]

DICTIONARY = "DICT_4X4_50"
#: The robot's base in the world (board) frame: world x is the robot's y, world y its -x, the
#: world origin 0.18 m in front of the base.
T_ROBOT_WORLD = make_transform(rot_z(math.pi / 2), [0.18, 0.0, 0.0])
#: Fixed board markers (re-localisation): id -> centre in the robot frame (m), 50 mm each,
#: beyond the arm's reach so nothing is ever put on them.
BOARD_MARKER_LENGTH_M = 0.05
BOARD_MARKERS_ROBOT_M = {20: (0.37, 0.22), 21: (0.37, -0.22), 22: (0.03, 0.37), 23: (0.03, -0.37)}
#: Object band and place band (radius from the base, m) and the base azimuths used.
OBJECT_RADII_M = (0.145, 0.25)
PLACE_RADIUS_M = 0.31
AZIMUTH_LIMIT_RAD = math.radians(80)
BOX_SIDE_M = 0.22  # six cubes on the daemon's 70 mm slots, the corner ones too (RoboEye VII-B)
BIN_SIDE_M = 0.05  # a bin takes one object (the box and ten bins share the place arc)
#: Room on the arc between the footprint circles of neighbouring bins' objects: the daemon
#: takes a bin's slot as free only when no other object's circle (the object turned any way)
#: comes within its own, and an object lands a few millimetres off its bin's centre.
BIN_CLEARANCE_M = 0.004
#: Centre-to-centre room beyond the larger half diagonal (the open jaws reach 36 mm out).
OBJECT_CLEARANCE_M = 0.03
#: Marker cubes are neutral (the colour detector must not take them for blocks).
CUBE_BGR = (205, 208, 210)
MAT_BGR = {"box": (70, 72, 78), "bin": (175, 175, 172)}
#: The fixed webcam (robot frame): above the workspace, looking down and forward.
FIXED_CAMERA_EYE_ROBOT_M = (-0.12, 0.0, 0.62)
FIXED_CAMERA_TARGET_ROBOT_M = (0.19, 0.0, 0.0)
#: The wrist camera (Visarm): on the gripper 90 mm behind and 45 mm beside the tip, looking
#: at the approach axis 120 mm ahead of the tip, image x along the jaw axis (tip frame x).
T_TIP_CAM = invert_transform(look_at([0.0, 0.045, -0.09], [0.0, 0.0, 0.12], up_world=[0, -1, 0]))
MARGIN_PX = 40
#: The calibration marker a user sticks on the gripper for `calibrate` (SimWorldSpec's
#: gripper_marker_id): a 40 mm marker printed on a white plate on an arm off the gripper's
#: side, 20 mm behind the tip and 70 mm beside the approach axis (off the jaw axis), facing
#: back along the approach axis (up when the gripper points down at the table, towards the
#: fixed camera); that far out it does not hide what is between the jaws from the camera.
GRIPPER_MARKER_LENGTH_M = 0.04
GRIPPER_PLATE_M = (0.056, 0.004)  # side, thickness
T_TIP_GRIPPER_PLATE = make_transform(np.diag([1.0, -1.0, -1.0]), [0.0, 0.07, -0.02])
GRIPPER_PLATE_BGR = (235, 235, 232)


@dataclass
class WorldObject:
    """A cube or a block: its pose is the bottom face centre, z up along the extrusion."""

    name: str
    kind: str  # "marker_cube" or "block"
    profile: ObjectProfile
    polygon_m: Array
    height_m: float
    colour_bgr: tuple[int, int, int]
    colour: str | None
    T_world_obj: Array
    held: bool = False
    version: int = 0  # bumped whenever the pose changes (the renderer's cache key)

    @property
    def marker_id(self) -> int | None:
        return self.profile.marker_id

    @property
    def half_width_m(self) -> float:
        return float(np.max(np.abs(self.polygon_m)))

    def centre_world(self) -> Array:
        return self.T_world_obj[:3, :3] @ [0.0, 0.0, self.height_m / 2] + self.T_world_obj[:3, 3]

    def top_world(self) -> Array:
        return self.T_world_obj[:3, :3] @ [0.0, 0.0, self.height_m] + self.T_world_obj[:3, 3]

    def yaw_rad(self) -> float:
        return float(math.atan2(self.T_world_obj[1, 0], self.T_world_obj[0, 0]))

    def move_to(self, T_world_obj: Array) -> None:
        self.T_world_obj = np.asarray(T_world_obj, dtype=float)
        self.version += 1

    def prism(self) -> R.Prism:
        top = None
        if self.profile.marker_id is not None and self.profile.marker_length_m is not None:
            top = R.marker_plane(DICTIONARY, self.profile.marker_id, self.profile.marker_length_m,
                                 make_transform(np.eye(3), [0.0, 0.0, PAPER_THICKNESS_M]))
        return R.Prism(self.polygon_m, self.height_m, self.T_world_obj.copy(), self.colour_bgr,
                       top)


@dataclass(frozen=True)
class Place:
    """A named place on the table (a mat the camera sees): centre in the world frame."""

    name: str
    centre_world_m: Array
    side_m: float
    yaw_rad: float
    accent_bgr: tuple[int, int, int] | None = None

    def clear_of(self, centre_world_m: Array, radius_m: float) -> bool:
        """A footprint within this circle (in plan) does not reach onto the mat."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        dx, dy = np.subtract(centre_world_m[:2], self.centre_world_m[:2])
        local = np.array([c * dx + s * dy, -s * dx + c * dy])
        outside = np.maximum(np.abs(local) - self.side_m / 2, 0.0)
        return bool(np.linalg.norm(outside) > radius_m)

    def plane(self) -> R.TexturedPlane:
        """A mat with a darker border; a colour bin has a small corner of its colour in the
        border (under the colour detector's minimum area, so it is never taken for a block,
        and farther from the centre than a block on the mat reaches, so it never joins one)."""
        n = 60
        base = np.array(MAT_BGR["box" if self.name == "box" else "bin"], np.uint8)
        texture = np.empty((n, n, 3), np.uint8)
        texture[:] = base // 2
        texture[3:-3, 3:-3] = base
        if self.accent_bgr is not None:
            dot = max(2, round(n * 0.009 / self.side_m))
            texture[:3, :dot] = self.accent_bgr
            texture[:dot, :3] = self.accent_bgr
        T = make_transform(rot_z(self.yaw_rad), [*self.centre_world_m[:2], PAPER_THICKNESS_M / 2])
        return R.TexturedPlane(texture, self.side_m, self.side_m, T)


@dataclass
class Layout:
    board: dict[int, Array]  # id -> T_world_marker
    objects: list[WorldObject]
    places: dict[str, Place]
    table_seed: int
    T_robot_world: Array = field(default_factory=lambda: T_ROBOT_WORLD.copy())

    def static_planes(self) -> list[R.TexturedPlane]:
        boards = [R.marker_plane(DICTIONARY, i, BOARD_MARKER_LENGTH_M, T)
                  for i, T in sorted(self.board.items())]
        return boards + [p.plane() for p in self.places.values()]


def gripper_marker_prism(T_world_tip: Array, marker_id: int) -> R.Prism:
    """The gripper's calibration plate, with its marker, where the tip is."""
    side, thickness = GRIPPER_PLATE_M
    top = R.marker_plane(DICTIONARY, marker_id, GRIPPER_MARKER_LENGTH_M,
                         make_transform(np.eye(3), [0.0, 0.0, PAPER_THICKNESS_M]))
    return R.Prism(np.array([[-side, -side], [side, -side], [side, side], [-side, side]]) / 2,
                   thickness, T_world_tip @ T_TIP_GRIPPER_PLATE, GRIPPER_PLATE_BGR, top)


def fixed_camera_pose() -> Array:
    """T_cam_world of the fixed webcam."""
    T_world_robot = invert_transform(T_ROBOT_WORLD)
    eye, target = transform_points(T_world_robot, np.array(
        [FIXED_CAMERA_EYE_ROBOT_M, FIXED_CAMERA_TARGET_ROBOT_M]))
    return look_at(eye, target)


def _world_of_robot_xy(xy_robot: Array, z: float = 0.0) -> Array:
    return transform_points(invert_transform(T_ROBOT_WORLD), np.array([[*xy_robot, z]]))[0]


def _reachable(profile: RobotProfile, obj: ObjectProfile, centre_world: Array,
               height_m: float) -> bool:
    """A pick of `obj` at this spot plans, with a safe path, for this arm."""
    top_robot = transform_points(T_ROBOT_WORLD, np.array([centre_world]))[0]
    top_robot[2] = height_m
    try:
        return plan_pick_place(profile, top_robot, None, obj).safety.ok
    except UserError:
        return False


def _in_view(camera: CameraModel, T_cam_world: Array, points_world: Array) -> bool:
    p = transform_points(T_cam_world, points_world)
    if np.any(p[:, 2] <= 0.05):
        return False
    uv = camera.project_points(p)
    return bool(np.all(uv >= MARGIN_PX) and np.all(uv[:, 0] <= camera.width - 1 - MARGIN_PX)
                and np.all(uv[:, 1] <= camera.height - 1 - MARGIN_PX))


def _footprint(obj: WorldObject) -> Array:
    """Corners of the object's top face in the world (for the view check)."""
    ring = np.column_stack([obj.polygon_m, np.full(len(obj.polygon_m), obj.height_m)])
    return transform_points(obj.T_world_obj, ring)


@dataclass(frozen=True)
class PlaceSpec:
    """A mat to lay on the place arc, and the footprint circle of what it is for."""

    name: str
    side_m: float
    accent_bgr: tuple[int, int, int] | None
    holds_radius_m: float


def _circle_m(obj: ObjectProfile) -> float:
    """The radius of a square object's footprint, turned any way on the table."""
    return obj.grasp_width_m / 2 * math.sqrt(2)


def make_layout(
    rng: np.random.Generator, profile: RobotProfile, cubes: list[ObjectProfile],
    blocks: list[tuple[str, ObjectProfile]], camera: CameraModel | None,
    T_cam_world: Array | None, max_tries: int = 4000,
) -> Layout:
    """Board markers, then places on an arc at PLACE_RADIUS_M, then the objects in the band
    OBJECT_RADII_M (apart from each other and off the box), each reachable and in view."""
    board = {i: make_transform(np.eye(3), _world_of_robot_xy(np.array(xy)))
             for i, xy in BOARD_MARKERS_ROBOT_M.items()}
    place_specs: list[PlaceSpec] = [PlaceSpec("box", BOX_SIDE_M, None, 0.0)]
    place_specs += [PlaceSpec(f"bin-{c.marker_id}", BIN_SIDE_M, None, _circle_m(c))
                    for c in cubes]
    for colour in dict.fromkeys(colour for colour, _ in blocks):
        widest = max(_circle_m(obj) for c, obj in blocks if c == colour)
        place_specs.append(PlaceSpec(f"bin-{colour}", BIN_SIDE_M, BLOCK_COLOURS_BGR[colour],
                                     widest))
    for _ in range(500):  # an order and random gaps where no mat covers a board marker
        order = [place_specs[i] for i in rng.permutation(len(place_specs))]
        places = _places_on_arc(rng, order)
        mats = list(places.values())
        if (all(p.clear_of(T[:3, 3], BOARD_MARKER_LENGTH_M / math.sqrt(2))
                for p in mats for T in board.values())
                and all(p.clear_of(q.centre_world_m, q.side_m / math.sqrt(2))
                        for p in mats for q in mats if p.side_m > q.side_m)):
            break  # and no bin on the box
    else:
        raise UserError("the box and the bins cannot be put apart and off the board markers")
    specs = [(f"cube-{c.marker_id}", "marker_cube", c, footprint_polygon("cube", c.grasp_width_m),
              c.grasp_width_m, CUBE_BGR, None) for c in cubes]
    for k, (colour, obj) in enumerate(blocks):
        size = next(s for s, e in BLOCK_SIZES_M.items() if abs(e - obj.grasp_width_m) < 1e-6)
        specs.append((f"block-{colour}-{k}", "block", obj,
                      footprint_polygon("cube", obj.grasp_width_m), BLOCK_SIZES_M[size],
                      BLOCK_COLOURS_BGR[colour], colour))
    placed: dict[str, WorldObject] = {}
    tries = 0
    for name, kind, obj, polygon, height, bgr, colour in sorted(  # big ones first: they fit
            specs, key=lambda spec: -spec[2].grasp_width_m):
        objects = list(placed.values())
        while True:
            tries += 1
            if tries > max_tries:
                raise UserError(f"cannot place {len(specs)} objects on the table "
                                f"(placed {len(objects)}); use fewer")
            radius = rng.uniform(*OBJECT_RADII_M)
            az = rng.uniform(-AZIMUTH_LIMIT_RAD, AZIMUTH_LIMIT_RAD)
            centre = _world_of_robot_xy(radius * np.array([math.cos(az), math.sin(az)]))
            half = float(np.max(np.abs(polygon))) * math.sqrt(2)
            if any(np.linalg.norm(centre[:2] - o.T_world_obj[:2, 3])
                   < max(half, o.half_width_m * math.sqrt(2)) + OBJECT_CLEARANCE_M
                   for o in objects):
                continue
            if not all(p.clear_of(centre, half) for p in places.values()):
                continue  # off the mats: a place starts empty
            candidate = WorldObject(name, kind, obj, polygon, height, bgr, colour,
                                    make_transform(rot_z(rng.uniform(-math.pi / 4, math.pi / 4)),
                                                   centre))
            if camera is not None and T_cam_world is not None and not _in_view(
                    camera, T_cam_world, _footprint(candidate)):
                continue
            if not _reachable(profile, obj, centre, height):
                continue
            placed[name] = candidate
            break
    ordered = [placed[spec[0]] for spec in specs]  # cubes by id, then blocks
    return Layout(board, ordered, places, int(rng.integers(8)))


def _arc_width_m(spec: PlaceSpec) -> float:
    """A mat's room on the arc: the mat and a tenth, and at least its object's circle with
    the clearance, so objects in neighbouring bins never claim each other's room."""
    return max(spec.side_m * 1.1, 2 * spec.holds_radius_m + BIN_CLEARANCE_M)


def _places_on_arc(rng: np.random.Generator, specs: list[PlaceSpec]) -> dict[str, Place]:
    """Mats side by side on the place arc, in the given order, with random gaps."""
    widths = np.array([_arc_width_m(spec) / PLACE_RADIUS_M for spec in specs])  # radians
    slack = 2 * AZIMUTH_LIMIT_RAD - widths.sum()
    if slack < 0:
        raise UserError(f"{len(specs)} bins and the box do not fit the arm's place arc")
    gaps = rng.dirichlet(np.ones(len(specs) + 1)) * slack
    before = np.concatenate([[0.0], np.cumsum(widths)[:-1]])
    starts = -AZIMUTH_LIMIT_RAD + np.cumsum(gaps[:-1]) + before
    places = {}
    for spec, start, width in zip(specs, starts, widths, strict=True):
        az = start + width / 2
        xy = PLACE_RADIUS_M * np.array([math.cos(az), math.sin(az)])
        # Square to the arc (a square's yaw is modulo 90 degrees, as the robot-world turn),
        # so neighbours on the arc stay apart.
        places[spec.name] = Place(spec.name, _world_of_robot_xy(xy), spec.side_m,
                                  float(az + rng.uniform(-0.05, 0.05)), spec.accent_bgr)
    return places
