"""The robosuite environment every task runs in: a Panda on a table with its wrist camera, OSC pose control at 20 Hz.

The environment steps its physics substep by substep itself (`control_step`) so that the wrist camera can be rendered
inside a control interval, and reads the robot state in the robot base frame for the dataset.
"""
from __future__ import annotations

import contextlib
import logging
import re
import time
from typing import Callable

import mujoco
import numpy as np

import echo_data.sim  # noqa: F401  (selects the headless GL backend before robosuite loads mujoco)
from echo_data.sim.geometry import mat_to_quat, mat_to_rotvec
from echo_data.sim.mjcf import material

# robosuite warns about optional extras (private macros, robosuite_models, mink) on every import.
logging.getLogger("robosuite_logs").addFilter(lambda record: record.levelno >= logging.ERROR)

from robosuite.controllers import load_composite_controller_config  # noqa: E402
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv  # noqa: E402
from robosuite.models.arenas import TableArena  # noqa: E402
from robosuite.models.tasks import ManipulationTask  # noqa: E402
from robosuite.utils.binding_utils import MjRenderContextOffscreen  # noqa: E402

CONTROL_HZ = 20
SUBSTEP_US = 2_000  # robosuite's physics timestep, 0.002 s
FRAME_US = 1_000_000 // CONTROL_HZ
SUBSTEPS = FRAME_US // SUBSTEP_US
WRIST_CAMERA = "robot0_eye_in_hand"
MIN_RESOLUTION, MAX_RESOLUTION = 32, 256
TABLE_TOP_Z = 0.8
TABLE_HALF = 0.4
FINGER_TRAVEL = 0.04  # m per Panda finger, fully open
# Arm home pose: fingertips 0.36 m above the table at (-0.155, 0), pointing straight down, fingers closing along
# world y. Higher than robosuite's default so no task object can touch the hand at reset and the wrist camera
# starts with the whole workspace in view.
HOME_QPOS = np.array([0.0, -0.3, 0.0, -2.65, 0.0, 2.35, np.pi / 4])


def osc_pose_config() -> dict:
    """robosuite's OSC_POSE arm controller taking absolute eef targets (pos + axis-angle) in the robot base frame."""
    config = load_composite_controller_config(controller="BASIC", robot="Panda")
    arm = config["body_parts"]["right"]
    arm.update(input_type="absolute", input_ref_frame="base")
    config["body_parts"] = {"right": arm}
    return config


def fast_render_xml(xml: str) -> str:
    """Turn off reflections and multisampling, the two big costs of software rendering (only edge pixels change)."""
    xml = re.sub(r'reflectance="[^"]*"', 'reflectance="0"', xml)
    if "<visual>" in xml:
        return xml.replace("<visual>", '<visual><quality offsamples="0"/>', 1)
    return xml.replace("<worldbody>", '<visual><quality offsamples="0"/></visual><worldbody>', 1)


class _OwnContextFreed(MjRenderContextOffscreen):
    """robosuite's offscreen render context, freed with its own GL context current. robosuite frees the MuJoCo
    render context in whichever GL context is current: with several environments in one process, dropping one
    deleted the textures and buffers of the one that rendered last, whose frames then came out as garbage."""

    def __del__(self):
        try:
            self.gl_ctx.make_current()
        except Exception:  # a context already gone: nothing of ours to protect
            pass
        super().__del__()


class StepTimer:
    """Wall seconds spent in physics (controller + integration) and in rendering; the rest is our own code."""

    def __init__(self) -> None:
        self.physics = 0.0
        self.render = 0.0


class WristEnv(ManipulationEnv):
    """A Panda on an 0.8 m table with one procedural task; wrist camera `robot0_eye_in_hand` at `resolution`^2.

    `task` is an `echo_data.sim.tasks.Task`: it adds its MJCF, places its objects on reset, and judges success.
    Robot joints get 0.02 rad Gaussian noise on reset, drawn from the episode seed. `fast_render` turns off floor
    reflections and multisampling and culls off-screen meshes (False: robosuite's stock rendering).
    """

    def __init__(self, task, resolution: int = 128, fast_render: bool = True):
        if not MIN_RESOLUTION <= resolution <= MAX_RESOLUTION:
            raise ValueError(f"resolution must be in [{MIN_RESOLUTION}, {MAX_RESOLUTION}], got {resolution}")
        self.task = task
        self.resolution = int(resolution)
        self.fast_render = fast_render
        self.timer = StepTimer()
        self._task_rng = np.random.default_rng(0)  # robosuite resets once while constructing
        self._bad_qacc = 0
        super().__init__(
            robots="Panda",
            controller_configs=osc_pose_config(),
            initialization_noise={"magnitude": 0.02, "type": "gaussian"},
            use_camera_obs=False,
            has_renderer=False,
            has_offscreen_renderer=True,
            render_camera=None,
            control_freq=CONTROL_HZ,
            lite_physics=True,
            horizon=10**9,
            ignore_done=True,
            hard_reset=False,
            camera_names=WRIST_CAMERA,
            camera_heights=self.resolution,
            camera_widths=self.resolution,
        )

    # --- model -----------------------------------------------------------------------------------------------
    def edit_model_xml(self, xml_str: str) -> str:
        xml_str = super().edit_model_xml(xml_str)
        return fast_render_xml(xml_str) if self.fast_render else xml_str

    def _load_model(self):
        super()._load_model()
        robot = self.robots[0].robot_model
        robot.set_base_xpos(robot.base_xpos_offset["table"](2 * TABLE_HALF))
        arena = TableArena(table_full_size=(2 * TABLE_HALF, 2 * TABLE_HALF, 0.05), table_offset=(0, 0, TABLE_TOP_Z))
        arena.set_origin([0, 0, 0])
        # A grained tabletop: the stock white ceramic is nearly featureless to an event camera.
        arena.asset.extend(material("echo_tabletop", "light-wood", texrepeat=(2, 2), specular=0.2))
        arena.table_visual.set("material", "echo_tabletop")
        self.model = ManipulationTask(mujoco_arena=arena, mujoco_robots=[robot], mujoco_objects=[])
        asset = self.task.build()
        self.model.asset.extend(asset.assets)
        self.model.worldbody.extend(asset.bodies)

    def _setup_references(self):
        super()._setup_references()
        robot = self.robots[0]
        self.eef_site = robot.eef_site_id["right"]
        self.base_body = self.sim.model.body_name2id(robot.robot_model.root_body)
        self.arm_qpos = np.array(robot._ref_joint_pos_indexes)
        gripper = robot.gripper["right"]
        self.finger_qpos = np.array([self.sim.model.get_joint_qpos_addr(j) for j in gripper.joints])
        self.finger_geoms = {
            side: {self.sim.model.geom_name2id(g) for g in gripper.important_geoms[f"{side}_finger"]}
            for side in ("left", "right")
        }
        self.gripper_geoms = {self.sim.model.geom_name2id(g) for g in gripper.contact_geoms}
        m = self.sim.model
        visible = (m.geom_rgba[:, 3] > 0) & (m.geom_group == 1)
        self._mesh_geoms = np.flatnonzero(visible & (m.geom_type == mujoco.mjtGeom.mjGEOM_MESH))
        self.task.bind(self.sim)
        robot.init_qpos = HOME_QPOS + np.deg2rad([self.task.start_turn_deg, 0, 0, 0, 0, 0, 0])

    def _reset_internal(self):
        super()._reset_internal()
        context = self.sim._render_context_offscreen
        if type(context) is MjRenderContextOffscreen:
            context.__class__ = _OwnContextFreed
        self.task.reset(self.sim, self._task_rng)

    def reward(self, action=None) -> float:
        return float(self._check_success())

    def _check_success(self) -> bool:
        return bool(self.task.success(self))

    # --- episodes --------------------------------------------------------------------------------------------
    def reset_episode(self, seed: int, settle_steps: int = 10) -> None:
        """Reset robot and objects from `seed` (object poses, joint noise), then let the scene settle."""
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0]))
        self._task_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 1]))
        self.reset()
        self._bad_qacc = self._bad_qacc_count()
        hold = self.hold_action(gripper=-1.0)
        for _ in range(settle_steps):
            self.control_step(hold)

    def _bad_qacc_count(self) -> int:
        return int(self.sim.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)

    @property
    def diverged(self) -> bool:
        """Whether the physics blew up since the episode's reset (MuJoCo then silently resets the state)."""
        return self._bad_qacc_count() != self._bad_qacc

    def control_step(self, action: np.ndarray, on_substep: Callable[[int], None] | None = None) -> None:
        """Apply one 20 Hz action over its physics substeps; `on_substep(i)` runs after substep i in 1..SUBSTEPS."""
        policy_step = True
        for i in range(1, SUBSTEPS + 1):
            t0 = time.perf_counter()
            self.sim.step1()
            self._pre_action(action, policy_step)
            self.sim.step2()
            self.timer.physics += time.perf_counter() - t0
            self.task.after_substep(self.sim)
            policy_step = False
            if on_substep is not None:
                on_substep(i)
        self.timestep += 1
        self.cur_time += self.control_timestep

    # --- state in the robot base frame -----------------------------------------------------------------------
    @property
    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation (3, 3) of the robot base."""
        d = self.sim.data
        return np.array(d.body_xpos[self.base_body]), np.array(d.body_xmat[self.base_body]).reshape(3, 3)

    @property
    def eef_world(self) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation (3, 3) of the grip site between the fingertips."""
        d = self.sim.data
        return np.array(d.site_xpos[self.eef_site]), np.array(d.site_xmat[self.eef_site]).reshape(3, 3)

    def to_base(self, pos: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        bp, br = self.base_pose
        return br.T @ (pos - bp), br.T @ rot

    def proprio(self) -> dict[str, np.ndarray]:
        """eef_pos (3,) m and eef_quat (4,) xyzw in the base frame, gripper opening in [0, 1], joints (7,) rad."""
        pos, rot = self.to_base(*self.eef_world)
        q = self.sim.data.qpos
        opening = (abs(q[self.finger_qpos[0]]) + abs(q[self.finger_qpos[1]])) / (2 * FINGER_TRAVEL)
        return {"eef_pos": pos, "eef_quat": mat_to_quat(rot), "gripper": np.float32(np.clip(opening, 0.0, 1.0)),
                "joints": np.array(q[self.arm_qpos])}

    def pose_action(self, pos_world: np.ndarray, rot_world: np.ndarray, gripper: float) -> np.ndarray:
        """(7,) OSC command: target pos (3,) and axis-angle (3,) in the base frame, gripper -1 open / +1 closed."""
        pos, rot = self.to_base(pos_world, rot_world)
        return np.concatenate([pos, mat_to_rotvec(rot), [gripper]])

    def hold_action(self, gripper: float) -> np.ndarray:
        return self.pose_action(*self.eef_world, gripper)

    # --- contacts ----------------------------------------------------------------------------------------------
    def touching(self, geoms_a: set[int], geoms_b: set[int]) -> bool:
        d = self.sim.data
        for c in d.contact[: d.ncon]:
            if (c.geom1 in geoms_a and c.geom2 in geoms_b) or (c.geom2 in geoms_a and c.geom1 in geoms_b):
                return True
        return False

    def grasping(self, geoms: set[int]) -> bool:
        """Both fingers touch `geoms` (robosuite's grasp rule)."""
        return all(self.touching(self.finger_geoms[s], geoms) for s in ("left", "right"))

    # --- cameras -----------------------------------------------------------------------------------------------
    def render_view(self, camera: str, height: int, width: int, segmentation: bool = False) -> np.ndarray:
        """(H, W, 3) uint8 image from `camera`, top row first ((H, W, 2) object type and id with `segmentation`)."""
        t0 = time.perf_counter()
        # robosuite renders into whichever GL context is current: with several environments in one process that
        # is the last one created, not necessarily this one's.
        self.sim._render_context_offscreen.gl_ctx.make_current()
        with self._culled(camera, height, width) if self.fast_render else contextlib.nullcontext():
            img = self.sim.render(width=width, height=height, camera_name=camera, segmentation=segmentation)
        self.timer.render += time.perf_counter() - t0
        return np.ascontiguousarray(img[::-1])

    @contextlib.contextmanager
    def _culled(self, camera: str, height: int, width: int):
        """Hide the mesh geoms whose bounding sphere lies outside the camera's view frustum while rendering.

        Exact: with reflections off and no shadow-casting light, a geom outside the frustum adds no pixel. It
        halves the software-rendered wrist frame, whose view rarely holds more than the hand of the 180k-triangle arm.
        """
        m, d = self.sim.model, self.sim.data
        cam = m.camera_name2id(camera)
        local = (d.geom_xpos[self._mesh_geoms] - d.cam_xpos[cam]) @ d.cam_xmat[cam].reshape(3, 3)
        r = m.geom_rbound[self._mesh_geoms]
        ty = np.tan(np.deg2rad(m.cam_fovy[cam]) / 2)
        tx = ty * width / height
        x, y, z = local.T
        outside = ((z > r) | ((np.abs(x) + z * tx) / np.hypot(1, tx) > r)
                   | ((np.abs(y) + z * ty) / np.hypot(1, ty) > r))
        hidden = self._mesh_geoms[outside]
        alpha = m.geom_rgba[hidden, 3].copy()
        m.geom_rgba[hidden, 3] = 0.0  # MuJoCo leaves fully transparent geoms out of the scene
        try:
            yield
        finally:
            m.geom_rgba[hidden, 3] = alpha

    def render_wrist(self) -> np.ndarray:
        """(R, R, 3) uint8 wrist image at nominal light, sRGB."""
        return self.render_view(WRIST_CAMERA, self.resolution, self.resolution)

    def wrist_share(self, geoms: set[int]) -> float:
        """Fraction of wrist-image pixels that show one of `geoms` (a segmentation render: occlusion counts)."""
        r = self.resolution
        seg = self.render_view(WRIST_CAMERA, r, r, segmentation=True)
        is_geom = seg[..., 0] == mujoco.mjtObj.mjOBJ_GEOM
        return float(np.isin(seg[..., 1][is_geom], np.fromiter(geoms, int)).sum()) / (r * r)
