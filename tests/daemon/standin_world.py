"""A minimal stand-in of roboeye.sim.world.SimWorld (the simworld developer's, contract in
the prompts' simworld-contract.md) for the daemon's tests until the real one lands.

Built from roboeye.sim.tabletop: marker cubes and colour blocks on the table, four fixed board
markers, a fixed camera; the world frame is the robot frame. The gripper model follows the
emulator's servo commands (a hook on `_write_joints`): a cube the jaws close on within
tolerance is carried (rendered at the jaws), released where the jaws open; a firmware reset
drops what the gripper holds. Selected by the daemon with ROBOEYE_SIM_WORLD=
tests.daemon.standin_world:SimWorld.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from roboeye.calibration.calibration_dir import (
    RobotCalibration,
    save_extrinsics,
    save_robot_calibration,
)
from roboeye.calibration.camera_file import save_camera_ros
from roboeye.calibration.extrinsics import Extrinsics
from roboeye.camera_model import CameraModel
from roboeye.geometry import invert_transform, make_transform, rot_z
from roboeye.profiles import ObjectProfile, RobotProfile, load_object_profiles
from roboeye.sim import render as R
from roboeye.sim.block_scenes import BLOCK_COLOURS_BGR
from roboeye.sim.emulator import FirmwareEmulator
from roboeye.sim.faults import ByteFaults, FirmwareFaults
from roboeye.sim.harness import InProcessFirmware
from roboeye.sim.pty_link import PtyFirmware
from roboeye.sim.scenes import default_camera
from roboeye.sim.tabletop import DICTIONARY, SimCube, Tabletop, firmware_config
from roboeye.vision.sources import Frame

BOARD = {40: (-0.06, 0.28), 41: (0.30, 0.28), 42: (0.33, -0.26), 43: (-0.06, -0.26)}
BOARD_LENGTH_M = 0.05
PLACES_MM = {"box": (120.0, -175.0, 0.0), "bin-1": (190.0, -110.0, 0.0),
             "bin-2": (120.0, -170.0, 0.0), "bin-3": (30.0, -210.0, 0.0),
             "bin-red": (190.0, -110.0, 0.0), "bin-green": (120.0, -170.0, 0.0),
             "bin-blue": (30.0, -210.0, 0.0)}
BLOCK_COLOURS = ("red", "green", "blue")
CUBE_SIDES_MM = (40, 45, 50, 40, 45, 50)


@dataclass(frozen=True)
class SimWorldSpec:
    profile: RobotProfile
    seed: int = 1
    n_marker_cubes: int = 6
    n_blocks: int = 4
    camera_mount: str = "fixed"
    faults: ByteFaults | None = None  # towards the firmware, a copy (seed + 1) back
    resolution: tuple[int, int] = (1920, 1080)
    firmware_faults: FirmwareFaults | None = None  # resets of our firmware's emulator
    camera_fps: float = 2.0


@dataclass(frozen=True)
class SimSetup:
    calibration_dir: Path
    board_layout: Path
    places_mm: dict[str, tuple[float, float, float]]
    object_profiles: Path
    colour_profile: str


def _scaled(camera: CameraModel, width: int, height: int) -> CameraModel:
    K = camera.K.copy()
    K[0] *= width / camera.width
    K[1] *= height / camera.height
    return replace(camera, width=width, height=height, K=K)


def _cube_profiles(n: int) -> list[ObjectProfile]:
    base = load_object_profiles()["aruco-cube-40"]
    out = []
    for i in range(n):
        side = CUBE_SIDES_MM[i % len(CUBE_SIDES_MM)] / 1000.0
        out.append(replace(base, name=f"cube-{i + 1}", marker_id=i + 1,
                           marker_length_m=side * 0.75, offset_z_m=-side / 2,
                           grasp_width_m=side))
    return out


def _scatter(objects: list[ObjectProfile], rng: np.random.Generator) -> list[SimCube]:
    """Objects in front of the arm (away from the places), within reach and 6.5 cm apart."""
    cubes: list[SimCube] = []
    for _ in range(10000):
        if len(cubes) == len(objects):
            return cubes
        radius = rng.uniform(0.15, 0.26)
        azimuth = rng.uniform(np.radians(-15), np.radians(85))
        xy = radius * np.array([np.cos(azimuth), np.sin(azimuth)])
        if any(np.linalg.norm(xy - c.position_world_m[:2]) < 0.062 for c in cubes):
            continue
        cubes.append(SimCube(objects[len(cubes)], (200, 200, 200),
                             np.array([xy[0], xy[1], 0.0]), float(rng.uniform(-0.6, 0.6))))
    raise ValueError(f"cannot place {len(objects)} objects 6.5 cm apart")


def _prism(cube: SimCube) -> R.Prism:
    """A marker cube, or a plain colour block (no marker on top)."""
    if cube.obj.marker_id is not None:
        return cube.prism()
    T_world_block = make_transform(rot_z(cube.yaw_rad), cube.position_world_m)
    return R.box_prism((cube.side_m,) * 3, T_world_block, cube.colour_bgr)


class SimWorld:
    def __init__(self, spec: SimWorldSpec) -> None:
        self.spec = spec
        rng = np.random.default_rng(spec.seed)
        cubes = _cube_profiles(spec.n_marker_cubes)
        blocks = [replace(load_object_profiles()["block-large"], name=f"block-{i}",
                          block_class="large") for i in range(spec.n_blocks)]
        self.table = Tabletop(spec.profile, _scatter(cubes + blocks, rng))
        for i, cube in enumerate(self.table.cubes[len(cubes):]):
            cube.colour_bgr = BLOCK_COLOURS_BGR[BLOCK_COLOURS[i % len(BLOCK_COLOURS)]]
        self.colours = {id(c): BLOCK_COLOURS[i % 3]
                        for i, c in enumerate(self.table.cubes[len(cubes):])}
        self.table.camera = _scaled(default_camera(), *spec.resolution)
        self.table.effects = R.Effects(blur_sigma_px=0.5, noise_std=1.0)
        self.emulator: FirmwareEmulator | None = None
        self._held = None
        self._T_jaws_cube: np.ndarray | None = None
        self._closed = False
        self._version = 0
        self._cache: tuple[int, np.ndarray] | None = None
        self._port: PtyFirmware | InProcessFirmware | None = None

    # ------------------------------------------------------------------ setup
    def write_setup(self, directory: Path) -> SimSetup:
        directory.mkdir(parents=True, exist_ok=True)
        cal = directory / "calibration"
        cal.mkdir(exist_ok=True)
        camera, T_cam_world = self.table.camera, self.table.T_cam_world
        save_camera_ros(cal / "camera.yaml", camera)
        save_extrinsics(cal / "extrinsics.yaml", Extrinsics(
            T_cam_world, 0.1, 16, camera.width, camera.height, "simulated"))
        save_robot_calibration(cal / "robot.yaml", RobotCalibration(
            "fixed", invert_transform(T_cam_world), None, None, np.eye(4), 0.1, 10, "simulated"))
        layout = directory / "LAYOUT.toml"
        layout.write_text(f'dictionary = "{DICTIONARY}"\n' + "".join(
            f"[[markers]]\nid = {i}\nlength_mm = {BOARD_LENGTH_M * 1000:g}\n"
            f"position_mm = [{x * 1000:g}, {y * 1000:g}, 0.3]\n" for i, (x, y) in BOARD.items()))
        objects = directory / "objects.toml"
        text = ""
        for cube in self.table.cubes:
            o = cube.obj
            ident = (f"marker_id = {o.marker_id}\nmarker_length_mm = {o.marker_length_m * 1000:g}"
                     if o.marker_id is not None else 'block_class = "large"')
            if o.marker_id is None and "block_class" in text:
                continue
            text += (f'[[objects]]\nname = "{o.name if o.marker_id else "block-large"}"\n'
                     f"{ident}\noffset_r_mm = 0\noffset_z_mm = {o.offset_z_m * 1000:g}\n"
                     f"offset_ef_mm = {o.offset_ef_m * 1000:g}\n"
                     f"grasp_width_mm = {o.grasp_width_m * 1000:g}\nyaw_symmetry_deg = 90\n\n")
        objects.write_text(text)
        return SimSetup(cal, layout, dict(PLACES_MM), objects, "default")

    # ------------------------------------------------------------------ firmware
    def _make_emulator(self, send) -> FirmwareEmulator:
        emulator = FirmwareEmulator(send, firmware_config(self.spec.profile),
                                    faults=self.spec.firmware_faults)
        write, reset = emulator._write_joints, emulator.reset

        def hooked_write(joints) -> None:
            write(joints)
            self._servo_written(np.array(joints, float))

        def hooked_reset() -> None:
            self._drop()
            reset()

        emulator._write_joints = hooked_write  # type: ignore[method-assign]
        emulator.reset = hooked_reset  # type: ignore[method-assign]
        self.emulator = emulator
        return emulator

    def _byte_faults(self) -> tuple[ByteFaults | None, ByteFaults | None]:
        faults = self.spec.faults
        if faults is None:
            return None, None
        return faults, replace(faults, seed=None if faults.seed is None else faults.seed + 1)

    async def start_firmware_pty(self) -> str:
        self._port = PtyFirmware(self._make_emulator, *self._byte_faults())
        return self._port.path

    async def start_firmware_in_process(self):
        self._port = InProcessFirmware(self._make_emulator, *self._byte_faults())
        return self._port.factory

    # ------------------------------------------------------------------ gripper model
    def _servo_written(self, servo: np.ndarray) -> None:
        gripper = self.spec.profile.gripper
        closed = abs(servo[-1] - gripper.servo_closed_deg) < 3
        if closed and not self._closed and self._held is None:
            cube = self.table.gripper_closes(servo)
            if cube is not None:
                self._held = cube
                T_cube = make_transform(rot_z(cube.yaw_rad), cube.position_world_m)
                self._T_jaws_cube = invert_transform(
                    self.table.jaws_pose_world(servo, cube.obj)) @ T_cube
        if not closed and self._closed and self._held is not None:
            self._release(servo)
        self._closed = closed
        if self._held is not None:
            self._version += 1

    def _release(self, servo: np.ndarray) -> None:
        cube, self._held = self._held, None
        T = self.table.jaws_pose_world(servo, cube.obj) @ self._T_jaws_cube
        centre = T @ np.array([0.0, 0.0, cube.side_m / 2, 1.0])  # it drops under its centre
        cube.position_world_m = np.array([centre[0], centre[1], 0.0])
        cube.yaw_rad = float(np.arctan2(T[1, 0], T[0, 0]))
        cube.held = False
        self._version += 1

    def _drop(self) -> None:
        if self._held is not None and self.emulator is not None:
            self._release(np.array(self.emulator.joints, float))
        self._closed = False

    # ------------------------------------------------------------------ camera
    def render(self) -> np.ndarray:
        if self._cache is not None and self._cache[0] == self._version:
            return self._cache[1]
        prisms = [_prism(c) for c in self.table.cubes if c is not self._held]
        if self._held is not None and self.emulator is not None:
            T = self.table.jaws_pose_world(np.array(self.emulator.joints, float),
                                           self._held.obj) @ self._T_jaws_cube
            held = replace(self._held, position_world_m=T[:3, 3],
                           yaw_rad=float(np.arctan2(T[1, 0], T[0, 0])))
            prisms.append(_prism(held))
        planes = [R.marker_plane(DICTIONARY, i, BOARD_LENGTH_M,
                                 make_transform(np.eye(3), [x, y, 0.0003]))
                  for i, (x, y) in BOARD.items()]
        image = R.render(R.Scene(planes=planes, prisms=prisms), self.table.camera,
                         self.table.T_cam_world, self.table.effects).image
        self._cache = (self._version, image)
        return image

    def camera_source(self) -> _Camera:
        return _Camera(self, self.spec.camera_fps)

    def truth(self) -> dict:
        out = []
        for cube in self.table.cubes:
            out.append({"name": cube.obj.name, "marker_id": cube.obj.marker_id,
                        "colour": self.colours.get(id(cube)),
                        "top_mm": [round(1000 * v, 2) for v in cube.marker_centre_world_m],
                        "held": cube is self._held})
        return {"objects": out, "places_mm": PLACES_MM}

    async def close(self) -> None:
        if self._port is not None:
            self._port.close()


class _Camera:
    """Frames at `fps` on the running loop's clock, rendered at capture time."""

    def __init__(self, world: SimWorld, fps: float) -> None:
        self.world = world
        self.fps = fps
        self.camera = world.table.camera
        self._index = 0
        self._next = 0.0

    async def open(self) -> None:
        self._next = asyncio.get_running_loop().time()

    async def read(self) -> Frame:
        from roboeye.daemon.sources import offload

        loop = asyncio.get_running_loop()
        await asyncio.sleep(max(0.0, self._next - loop.time()))
        t = loop.time()
        self._next = t + 1.0 / self.fps
        image = await offload(self.world.render)
        self._index += 1
        return Frame(image, t, self._index - 1)

    async def close(self) -> None:
        pass
