"""One controller in C MuJoCo (host): its binding to a compiled model and one episode.

:func:`bind_controller` compiles the MJCF once and resolves all names (sensors,
actuators, trunk, feet) to ids / addresses -> :class:`SimBinding`. :class:`Episode` is
one simulated run on a binding: the reset, then one control tick per call -- the episode
of :mod:`neuroevo.simulation.evaluate`'s runs and speed protocol, of the viewer and videos of
:mod:`neuroevo.analysis.render` and of :class:`neuroevo.simulation.ball.BallEpisode`.

Simulation of one control tick (``dt = 1 / update_hz``, ``n_substeps = dt / timestep``),
the same sequence as the MJX environment ``neuroevo.simulation.envs.ers7.ERS7Env.step``: read the
input sensors from ``data.sensordata`` (MuJoCo computes them at the start of each
physics step, so after a tick they describe the state one timestep (2 ms) before its
end -- the same in MJX), :func:`neuroevo.core.controller.tick` (float64), write ``data.ctrl``,
``mj_step`` ``n_substeps`` times. The trunk pose is read from the freejoint ``qpos``
(the pose at the end of the tick). Falls use ``ers7.fall_check`` (trunk below
``ers7.MIN_HEIGHT``, tilted beyond ``ers7.MAX_TILT_DEG``, or the trunk capsule touching
the ground), the criterion of training.

Latency (the real robot's OPEN-R pipeline), in control ticks: with a command
delay of k ticks the set point computed at tick t reaches the servo at tick t + k (until
then the servo holds the ``home`` keyframe's ctrl); with a sensor delay of k ticks the
network at tick t reads the joint angles tick t - k read (before the first tick: the
reading of tick 0).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from neuroevo.core import controller
from neuroevo.core.controller import Controller
from neuroevo.core.export import as_controller
from neuroevo.core.files import REPO_ROOT, model_file
from neuroevo.simulation.envs import ers7



@dataclass(frozen=True, eq=False)
class SimBinding:
    """A compiled model with every name the controller uses resolved (read-only; one
    binding can be shared by threads, each run creates its own ``MjData``)."""

    model: mujoco.MjModel
    model_path: Path
    world: ers7.World           # the ERS-7's ids (the world contract, simulation/envs/ers7.py)
    sensor_adr: np.ndarray      # (n_in,) int, sensordata address of each input sensor
    actuator_id: np.ndarray     # (n_out,) int, actuator id of each controller output
    n_substeps: int             # physics steps per control tick
    control_dt: float           # s, 1 / update_hz

    @property
    def trunk_body(self) -> int:
        return self.world.trunk_body_id

    @property
    def perturb_qadr(self) -> np.ndarray:
        """(12,) qpos addresses of the joints perturbed at reset (JOINT_NAMES order)."""
        return self.world.qpos_adr


def resolve_model_path(ctrl: Controller, model_path=None) -> Path:
    """``model_path`` (absolute or relative to the cwd) if given, else ``ctrl.model``
    (relative to the repository root, or a name of the package's models such as
    ``models/ers7_scene.xml``: :func:`neuroevo.core.files.model_file`)."""
    try:
        if model_path is not None:
            return model_file(model_path)
        return model_file(ctrl.model, base=REPO_ROOT)
    except FileNotFoundError as e:
        src = "model_path" if model_path is not None else f"{ctrl.source}: model"
        raise FileNotFoundError(f"{src}: {e}") from None


def _name_id(m, objtype, name, what, source):
    i = mujoco.mj_name2id(m, objtype, name)
    if i < 0:
        raise ValueError(f"{source}: {what} {name!r} not found in the MJCF model")
    return i


def bind_controller(ctrl, model_path=None, mj_model=None) -> SimBinding:
    """Compile the MJCF (``model_path`` or the controller's ``model``) and resolve the
    controller's sensors / actuators, the trunk, the feet and the ``home`` keyframe.

    Raises if a name is missing, a sensor is not scalar, or ``1 / update_hz`` is not an
    integer multiple of the model timestep. ``mj_model``: an already compiled (e.g.
    modified) model to use instead of compiling the file (the path is then only a label).
    """
    ctrl = as_controller(ctrl)
    if mj_model is not None:
        path = Path(model_path) if model_path is not None else REPO_ROOT / ctrl.model
        m = mj_model
    else:
        path = resolve_model_path(ctrl, model_path)
        m = ers7._load_model(path)
    src = ctrl.source
    S = mujoco.mjtObj

    sensor_adr = []
    for name in ctrl.sensors:
        sid = _name_id(m, S.mjOBJ_SENSOR, name, "sensor", f"{src} (model {path})")
        if m.sensor_dim[sid] != 1:
            raise ValueError(f"{src}: sensor {name!r} has dimension {m.sensor_dim[sid]}, "
                             f"controller inputs must be scalar sensors")
        sensor_adr.append(m.sensor_adr[sid])
    actuator_id = [_name_id(m, S.mjOBJ_ACTUATOR, name, "actuator", f"{src} (model {path})")
                   for name in ctrl.actuators]

    world = ers7.bind(m, path)   # trunk, feet, touch sensors, keyframe, joints
    dt = 1.0 / ctrl.update_hz
    ratio = dt / m.opt.timestep
    n_sub = int(round(ratio))
    if n_sub < 1 or abs(ratio - n_sub) > 1e-6 * max(1.0, ratio):
        raise ValueError(f"{src}: control period 1/update_hz = {dt:g} s is not an integer "
                         f"multiple of the model timestep {m.opt.timestep:g} s ({path})")
    return SimBinding(
        model=m, model_path=path, world=world, sensor_adr=np.array(sensor_adr, np.int64),
        actuator_id=np.array(actuator_id, np.int64), n_substeps=n_sub, control_dt=dt)


def check_delay(k) -> int:
    """``k`` as a whole number of ticks >= 0 (a latency), else ValueError."""
    if int(k) != k or k < 0:
        raise ValueError(f"latency must be a whole number of ticks >= 0, got {k!r}")
    return int(k)


_BAD_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                 mujoco.mjtWarning.mjWARN_BADQACC)


class Episode:
    """One simulated run: reset in ``__init__``, one control tick per :meth:`tick`."""

    def __init__(self, b: SimBinding, ctrl: Controller, noise: float,
                 rng: np.random.Generator, command_delay: int = 0, sensor_delay: int = 0):
        self.b, self.ctrl = b, ctrl
        self.cmd_delay, self.sens_delay = check_delay(command_delay), check_delay(sensor_delay)
        m = b.model
        self.d = mujoco.MjData(m)
        w = b.world
        mujoco.mj_resetDataKeyframe(m, self.d, w.home_key)
        if noise > 0:    # the reset rule of every backend, the protocol's own generator
            self.d.qpos[w.qpos_adr] = ers7.perturbed_joints(
                self.d.qpos[w.qpos_adr], rng.uniform(-noise, noise, 12), w.jnt_range)
        self.d.qvel[:] = 0.0
        mujoco.mj_forward(m, self.d)
        if self.cmd_delay or self.sens_delay:  # the backends' delay rule (one definition)
            from neuroevo.simulation.dr_latency import DelayLine
            self.cmd_line = DelayLine(self.d.ctrl[b.actuator_id][None], [self.cmd_delay])
            self.sens_line = DelayLine(self.d.sensordata[b.sensor_adr][None],
                                       [self.sens_delay])
        self.a = ctrl.initial_activation.copy()
        self.k = 0  # ticks done
        self.diverged = False  # MuJoCo hit NaN / huge values (and reset the state)

    def pose(self):
        """(x, y, z, yaw, up_z, fallen) of the trunk now (``ers7.observe``, the world
        contract). yaw: heading of the body x axis (rad); up_z: cos of the tilt."""
        o = ers7.observe(self.b.world, self.d.qpos, self.d.sensordata)
        # ers7.heading's formula in scalar math: numpy's arctan2 differs from libm's in
        # the last bit for some angles, which would move the protocol's recorded speeds
        w, x, y, z = (float(v) for v in o.quat)
        yaw = math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))
        return (float(o.pos[0]), float(o.pos[1]), float(o.pos[2]), yaw,
                float(ers7.up_z(o.quat)), bool(o.fallen))

    def foot_contacts(self) -> np.ndarray:
        """(4,) bool: the foot touch sensors (``ers7.observe``; any contact of the foot
        ball, floor or obstacle, at the last physics step), ers7.LEGS order."""
        return ers7.observe(self.b.world, self.d.qpos, self.d.sensordata).contacts.copy()

    def tick(self, record: dict | None = None):
        m, d, b = self.b.model, self.d, self.b
        s = d.sensordata[b.sensor_adr]
        if self.sens_delay:  # reading of tick k - delay (tick 0's before)
            s = self.sens_line.through(self.k, s[None])[0].copy()
        self.a, u = controller.tick(self.ctrl, self.a, s)
        # with a command delay: the set point of tick k - delay (the keyframe ctrl before)
        d.ctrl[b.actuator_id] = self.cmd_line.through(self.k, u[None])[0] if self.cmd_delay else u
        mujoco.mj_step(m, d, b.n_substeps)
        self.k += 1
        self.diverged = self.diverged or any(d.warning[w].number for w in _BAD_WARNINGS)
        if record is not None:
            record["sensors"].append(s)
            record["ctrl"].append(u)
            record["activation"].append(self.a.copy())
            record["contact"].append(self.foot_contacts())
