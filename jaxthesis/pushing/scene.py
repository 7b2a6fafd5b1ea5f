"""The classroom scenes of chapter 1 as MJX models (table A.1), generated as MJCF here.

Collision bits (MJX has no cylinder-box pair; every candidate pair costs solver rows): wheels and
casters (2/0) touch only the robot floor; chassis (4/0) walls and boxes; boxes (1/5) the box
floor, walls, chassis, each other; box floor (0/1) boxes; robot floor (0/2); walls (0/5). Two
coincident floors let friction bands act on boxes only, and ``priority`` makes the box-floor
coefficient exactly the band's mu (MuJoCo would take the larger).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import mujoco
import numpy as np

from jaxthesis.core.physics import mjx

# --- The room (table A.1) ---
ROOM_X = (-3.42, 3.53)  # m, layout range
ROOM_Y = (-2.80, 2.72)  # m
ROOM_HEIGHT = 3.0  # m
GRAVITY = 9.8  # m/s^2, table A.1 uses (0, 0, -9.8)

# --- The robot: a Fetch-like differential-drive base (table A.1) ---
ROBOT_MASS = 50.0  # kg, table A.1 (the real Fetch is heavier)
ROBOT_SIZE = (0.51, 0.56, 1.1)  # m: length (forward x), width (y), height
# Fetch's base: wheel radius 0.0605 m (16.5289 rad/m, diff_drive_base.cpp), track
# 0.37476 m, wheel limits 8.85 N m / 17.4 rad/s (fetch.urdf); the dissertation caps at 8.7 rad/s.
WHEEL_RADIUS = 0.0605  # m
TRACK_WIDTH = 0.37476  # m
MAX_WHEEL_SPEED = 8.7  # rad/s, v of section 1.5.2
WHEEL_EFFORT = 8.85  # N m per wheel
WHEEL_MASS = 1.0  # kg each; the base body carries the rest of ROBOT_MASS
WHEEL_FRICTION = 1.0  # rubber on floor; priority 2 makes it independent of the bands
CASTER_RADIUS = 0.03  # m; frictionless (condim 1) spheres stand in for passive casters
CASTER_X = 0.2  # m, front and back of the axle
CASTER_GAP = 0.002  # m
CHASSIS_BOTTOM = 0.05  # m, clearance under the chassis collision box
ROBOT_COM_HEIGHT = 0.25  # m: Fetch's mass sits in its base
WHEEL_KV = 20.0  # N m s/rad, velocity-servo gain (force = kv (omega* - omega), then clipped)
WHEEL_ARMATURE = 0.01  # kg m^2, rotor inertia; keeps the servo stable when a wheel is unloaded

# Chassis-box friction, priority 1 over the boxes: at the box's 0.5 the pushing face
# pressed the box down and the 50 kg box (245 N of the 292 N the wheels allow) crawled; 0.25 is
# Bullet's 0.5 x 0.5.
CHASSIS_FRICTION = 0.25

# --- Boxes ---
BOX_FRICTION = 0.5  # tables A.2 and A.4 (box lateral friction)
WALL_FRICTION = 0.5

# --- Physics ---
PHYSICS_DT = 1.0 / 240.0  # s, table A.1
ACTION_DT = 0.1  # s, table A.1
# Newton 12 / line search 8: fewer throw and tip boxes (docs/chapter1.md, "The study").
SOLVER_ITERATIONS = 12
SOLVER_LS_ITERATIONS = 8
SOLVER_TOLERANCE = 1e-8
# MJX builds solver rows for every candidate contact; the deepest 32 keep every touching one.
MAX_CONTACT_POINTS = 32

# contype / conaffinity bits (see the module docstring)
_BIT_BOX, _BIT_ROBOT_FLOOR, _BIT_CHASSIS = 1, 2, 4


@dataclasses.dataclass(frozen=True)
class BoxSpec:
    """One box: full dimensions (m) along its own x, y, z and nominal mass (kg); tasks replace
    ``body_mass`` from their params, so other masses need no new model.
    """

    name: str
    size: tuple[float, float, float]
    mass: float
    rgba: tuple[float, float, float, float] = (0.8, 0.6, 0.3, 1.0)


@dataclasses.dataclass(frozen=True)
class Band:
    """A floor band for the boxes: y in [y_low, y_high], friction mu (nominal)."""

    y_low: float
    y_high: float
    mu: float
    rgba: tuple[float, float, float, float] = (0.6, 0.6, 0.6, 1.0)


def _fmt(values: Sequence[float]) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _robot_xml(pos: tuple[float, float]) -> str:
    length, width, height = ROBOT_SIZE
    base_mass = ROBOT_MASS - 2 * WHEEL_MASS
    # Inertia of a uniform box of the footprint and the lower 0.5 m (where the mass is).
    lower = 2 * ROBOT_COM_HEIGHT
    ixx = base_mass / 12 * (width**2 + lower**2)
    iyy = base_mass / 12 * (length**2 + lower**2)
    izz = base_mass / 12 * (length**2 + width**2)
    half_h = (height - CHASSIS_BOTTOM) / 2
    r = WHEEL_RADIUS
    half_track = TRACK_WIDTH / 2
    caster_z = CASTER_RADIUS + CASTER_GAP
    wheel_geom = (
        f'type="sphere" size="{r:.6g}" mass="{WHEEL_MASS:.6g}" contype="{_BIT_ROBOT_FLOOR}" '
        f'conaffinity="0" priority="2" friction="{WHEEL_FRICTION:.6g} 0.005 0.0001" '
        'rgba="0.1 0.1 0.1 1"'
    )
    caster_geom = (
        f'type="sphere" size="{CASTER_RADIUS:.6g}" contype="{_BIT_ROBOT_FLOOR}" conaffinity="0" '
        'priority="2" condim="1" friction="0 0 0" mass="0" rgba="0.3 0.3 0.3 1"'
    )
    return f"""
    <body name="robot" pos="{pos[0]:.6g} {pos[1]:.6g} 0">
      <freejoint name="robot_root"/>
      <inertial pos="0 0 {ROBOT_COM_HEIGHT:.6g}" mass="{base_mass:.6g}"
                diaginertia="{ixx:.6g} {iyy:.6g} {izz:.6g}"/>
      <geom name="chassis" type="box" pos="0 0 {CHASSIS_BOTTOM + half_h:.6g}"
            size="{length / 2:.6g} {width / 2:.6g} {half_h:.6g}" contype="{_BIT_CHASSIS}"
            conaffinity="0" mass="0" priority="1" friction="{CHASSIS_FRICTION:.6g} 0.005 0.0001"
            rgba="0.35 0.36 0.38 1"/>
      <geom name="caster_front" pos="{CASTER_X:.6g} 0 {caster_z:.6g}" {caster_geom}/>
      <geom name="caster_back" pos="{-CASTER_X:.6g} 0 {caster_z:.6g}" {caster_geom}/>
      <site name="heading" pos="{length / 2:.6g} 0 0.6" size="0.03" rgba="1 0 0 1"/>
      <body name="right_wheel" pos="0 {-half_track:.6g} {r:.6g}">
        <joint name="right_wheel" type="hinge" axis="0 1 0" armature="{WHEEL_ARMATURE:.6g}"/>
        <geom name="right_wheel" {wheel_geom}/>
      </body>
      <body name="left_wheel" pos="0 {half_track:.6g} {r:.6g}">
        <joint name="left_wheel" type="hinge" axis="0 1 0" armature="{WHEEL_ARMATURE:.6g}"/>
        <geom name="left_wheel" {wheel_geom}/>
      </body>
    </body>"""


def _room_geoms() -> list[str]:
    """The robot's floor and the four walls."""
    x0, x1 = ROOM_X
    y0, y1 = ROOM_Y
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    hx, hy, hz = (x1 - x0) / 2, (y1 - y0) / 2, ROOM_HEIGHT / 2
    wall = (
        f'type="plane" contype="0" conaffinity="{_BIT_BOX | _BIT_CHASSIS}" '
        f'friction="{WALL_FRICTION:.6g} 0.005 0.0001" rgba="0.9 0.9 0.85 0.15"'
    )
    return [
        f'<geom name="robot_floor" type="plane" pos="{cx:.6g} {cy:.6g} 0" '
        f'size="{hx:.6g} {hy:.6g} 0.1" contype="0" conaffinity="{_BIT_ROBOT_FLOOR}" '
        'rgba="0 0 0 0"/>',
        f'<geom name="wall_x_low" pos="{x0:.6g} {cy:.6g} {hz:.6g}" zaxis="1 0 0" '
        f'size="{hz:.6g} {hy:.6g} 0.1" {wall}/>',
        f'<geom name="wall_x_high" pos="{x1:.6g} {cy:.6g} {hz:.6g}" zaxis="-1 0 0" '
        f'size="{hz:.6g} {hy:.6g} 0.1" {wall}/>',
        f'<geom name="wall_y_low" pos="{cx:.6g} {y0:.6g} {hz:.6g}" zaxis="0 1 0" '
        f'size="{hx:.6g} {hz:.6g} 0.1" {wall}/>',
        f'<geom name="wall_y_high" pos="{cx:.6g} {y1:.6g} {hz:.6g}" zaxis="0 -1 0" '
        f'size="{hx:.6g} {hz:.6g} 0.1" {wall}/>',
    ]


def _band_geoms(bands: Sequence[Band]) -> list[str]:
    """The box floor: one plane for one band (cheapest collision), else a box tile per band."""
    x0, x1 = ROOM_X
    y0, y1 = ROOM_Y
    cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
    floor = f'contype="0" conaffinity="{_BIT_BOX}" priority="1"'
    if len(bands) == 1:
        b = bands[0]
        return [f'<geom name="band_0" type="plane" pos="{cx:.6g} {cy:.6g} 0" '
                f'size="{hx:.6g} {hy:.6g} 0.1" friction="{b.mu:.6g} 0.005 0.0001" {floor} '
                f'rgba="{_fmt(b.rgba)}"/>']
    return [f'<geom name="band_{i}" type="box" pos="{cx:.6g} {(b.y_low + b.y_high) / 2:.6g} '
            f'-0.05" size="{hx:.6g} {(b.y_high - b.y_low) / 2:.6g} 0.05" '
            f'friction="{b.mu:.6g} 0.005 0.0001" {floor} rgba="{_fmt(b.rgba)}"/>'
            for i, b in enumerate(bands)]


def _goal_geoms(goal_rect: tuple[float, float, float, float] | None,
               goal_circle: float | None) -> list[str]:
    """The goal regions, drawn only."""
    parts = []
    decor = 'contype="0" conaffinity="0"'
    if goal_rect is not None:
        gx0, gx1, gy0, gy1 = goal_rect
        parts.append(
            f'<geom name="goal" type="box" pos="{(gx0 + gx1) / 2:.6g} {(gy0 + gy1) / 2:.6g} '
            f'0.001" size="{(gx1 - gx0) / 2:.6g} {(gy1 - gy0) / 2:.6g} 0.001" {decor} '
            'rgba="0.2 0.8 0.3 0.5"/>'
        )
    if goal_circle is not None:
        parts.append(
            f'<geom name="goal" type="cylinder" pos="0 0 0.001" size="{goal_circle:.6g} 0.001" '
            f'{decor} rgba="0.2 0.8 0.3 0.3"/>'
        )
    return parts


def _box_bodies(boxes: Sequence[BoxSpec]) -> list[str]:
    return [f"""
    <body name="{box.name}" pos="{1.0 + i:.6g} 0 {box.size[2] / 2:.6g}">
      <freejoint name="{box.name}_root"/>
      <geom name="{box.name}" type="box" size="{_fmt([x / 2 for x in box.size])}"
            mass="{box.mass:.6g}" contype="{_BIT_BOX}" conaffinity="{_BIT_BOX | _BIT_CHASSIS}"
            friction="{BOX_FRICTION:.6g} 0.005 0.0001" rgba="{_fmt(box.rgba)}"/>
    </body>""" for i, box in enumerate(boxes)]


def scene_xml(*, boxes: Sequence[BoxSpec], bands: Sequence[Band],
              goal_rect: tuple[float, float, float, float] | None = None,
              goal_circle: float | None = None, timestep: float = PHYSICS_DT,
              iterations: int = SOLVER_ITERATIONS, ls_iterations: int = SOLVER_LS_ITERATIONS,
              tolerance: float = SOLVER_TOLERANCE,
              max_contact_points: int = MAX_CONTACT_POINTS) -> str:
    """MJCF of the classroom with the robot, ``boxes`` and the box floor ``bands``.

    Args:
        bands: one band becomes an infinite plane (cheapest); several become box tiles.
        goal_rect, goal_circle: goal regions, drawn only.
        iterations, ls_iterations, tolerance: the Newton solver's settings.
        max_contact_points: contacts kept per step, deepest first (0: all candidates).
    """
    parts = [*_room_geoms(), *_band_geoms(bands), *_goal_geoms(goal_rect, goal_circle),
             _robot_xml((0.0, 0.0)), *_box_bodies(boxes)]
    world = "\n    ".join(parts)
    kv, effort, vmax = WHEEL_KV, WHEEL_EFFORT, MAX_WHEEL_SPEED
    servo = (
        f'kv="{kv:.6g}" ctrlrange="{-vmax:.6g} {vmax:.6g}" forcerange="{-effort:.6g} {effort:.6g}"'
    )
    custom = (
        f'<custom><numeric name="max_contact_points" data="{max_contact_points}"/></custom>'
        if max_contact_points > 0
        else ""
    )
    return f"""<mujoco model="classroom">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep:.10g}" gravity="0 0 {-GRAVITY:.6g}" integrator="implicitfast"
          cone="pyramidal" solver="Newton" iterations="{iterations}"
          ls_iterations="{ls_iterations}" tolerance="{tolerance:.6g}"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  {custom}
  <worldbody>
    <light pos="0 0 2.9" dir="0 0 -1" directional="true"/>
    {world}
  </worldbody>
  <actuator>
    <!-- order [right, left]: [0.5v, -0.5v] is the dissertation's "turn left" -->
    <velocity name="right_wheel" joint="right_wheel" {servo}/>
    <velocity name="left_wheel" joint="left_wheel" {servo}/>
  </actuator>
</mujoco>
"""


@dataclasses.dataclass(frozen=True)
class Scene:
    """A compiled scene: the MuJoCo model (host), its MJX copy, and the indices tasks need.

    ``mjx_model`` is a closure constant of the env, never traced (some fields are numpy). qpos /
    qvel addresses of the free joints and wheels, body and geom ids to classify contacts,
    ``box_size`` [K, 3] (its footprint feeds eq. 1.7) and ``n_substeps`` per action.
    """

    mj_model: mujoco.MjModel
    mjx_model: mjx.Model
    robot_qpos: int
    robot_qvel: int
    box_qpos: np.ndarray
    box_qvel: np.ndarray
    wheel_qvel: np.ndarray
    box_body: np.ndarray
    band_geom: np.ndarray
    chassis_geom: int
    wall_geom: np.ndarray
    box_geom: np.ndarray
    box_size: np.ndarray
    n_substeps: int


def build_scene(
    *,
    boxes: Sequence[BoxSpec],
    bands: Sequence[Band],
    goal_rect: tuple[float, float, float, float] | None = None,
    goal_circle: float | None = None,
    physics_dt: float = PHYSICS_DT,
    action_dt: float = ACTION_DT,
    iterations: int = SOLVER_ITERATIONS,
    ls_iterations: int = SOLVER_LS_ITERATIONS,
    tolerance: float = SOLVER_TOLERANCE,
    max_contact_points: int = MAX_CONTACT_POINTS,
) -> Scene:
    """Compiles :func:`scene_xml` and collects the indices; see it for the arguments."""
    n_substeps = round(action_dt / physics_dt)
    if abs(n_substeps * physics_dt - action_dt) > 1e-9:
        raise ValueError(f"action_dt {action_dt} is not a multiple of physics_dt {physics_dt}")
    xml = scene_xml(
        boxes=boxes,
        bands=bands,
        goal_rect=goal_rect,
        goal_circle=goal_circle,
        timestep=physics_dt,
        iterations=iterations,
        ls_iterations=ls_iterations,
        tolerance=tolerance,
        max_contact_points=max_contact_points,
    )
    mj_model = mujoco.MjModel.from_xml_string(xml)

    def jid(name: str) -> int:
        return mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, name)

    def gid(name: str) -> int:
        return mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_GEOM, name)

    def bid(name: str) -> int:
        return mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, name)

    root = jid("robot_root")
    box_joints = [jid(f"{b.name}_root") for b in boxes]
    return Scene(
        mj_model=mj_model,
        # this process's own device (mjx's default is process 0's under jaxthesis.core.distributed)
        mjx_model=mjx.put_model(mj_model, device=jax.local_devices()[0]),
        robot_qpos=int(mj_model.jnt_qposadr[root]),
        robot_qvel=int(mj_model.jnt_dofadr[root]),
        box_qpos=np.array([mj_model.jnt_qposadr[j] for j in box_joints]),
        box_qvel=np.array([mj_model.jnt_dofadr[j] for j in box_joints]),
        wheel_qvel=np.array([mj_model.jnt_dofadr[jid(n)] for n in ("right_wheel", "left_wheel")]),
        box_body=np.array([bid(b.name) for b in boxes]),
        band_geom=np.array([gid(f"band_{i}") for i in range(len(bands))]),
        chassis_geom=gid("chassis"),
        wall_geom=np.array([gid(f"wall_{s}") for s in ("x_low", "x_high", "y_low", "y_high")]),
        box_geom=np.array([gid(b.name) for b in boxes]),
        box_size=np.array([b.size for b in boxes], dtype=np.float64),
        n_substeps=n_substeps,
    )
