"""Controllers in C MuJoCo (host): a controller's binding to a compiled model, and runs
of it in the C backend's worlds.

:func:`bind_controller` compiles the MJCF once and resolves all names (sensors,
actuators, trunk, feet) to ids / addresses -> :class:`SimBinding`. :class:`Trials` is P
simulated runs on a binding, one world each of the C population rollout's
:class:`~neuroevo.simulation.backends.cmujoco_parts.Worlds` (one ``mujoco.batch`` call
steps every running world of a tick): the reset, then one control tick per call -- the
runs of :mod:`neuroevo.simulation.evaluate` (``run_controller``: one; the speed
protocol: one per trial), of the viewer and videos of :mod:`neuroevo.analysis.render`
and of :class:`neuroevo.simulation.ball.BallEpisode`. Validity is the world contract's
rule with C MuJoCo's instability warnings (``Worlds.valid``), as in the population
rollout.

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
from neuroevo.simulation.envs.mjx_env import substeps_per_tick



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


def controller_model_path(ctrl: Controller, model_path=None) -> Path:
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
        path = controller_model_path(ctrl, model_path)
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
    try:   # the environment's rule (simulation/envs)
        n_sub = substeps_per_tick(dt, m.opt.timestep, None, path)
    except ValueError:
        raise ValueError(f"{src}: control period 1/update_hz = {dt:g} s is not an integer "
                         f"multiple of the model timestep {m.opt.timestep:g} s ({path})") from None
    return SimBinding(
        model=m, model_path=path, world=world, sensor_adr=np.array(sensor_adr, np.int64),
        actuator_id=np.array(actuator_id, np.int64), n_substeps=n_sub, control_dt=dt)


def check_delay(k) -> int:
    """``k`` as a whole number of ticks >= 0 (a latency), else ValueError."""
    if int(k) != k or k < 0:
        raise ValueError(f"latency must be a whole number of ticks >= 0, got {k!r}")
    return int(k)


class Trials:
    """P runs of one controller on a binding, one world each in the C backend's
    :class:`~neuroevo.simulation.backends.cmujoco_parts.Worlds` (one ``mujoco.batch``
    call steps every running world of a tick): the reset in ``__init__``, then one control
    tick of the runs ``ids`` per :meth:`tick`.

    Runs advance in lockstep: run i has done ``k[i]`` ticks, and :meth:`tick` of a run
    that the caller stopped ticking is not allowed (its world keeps its last state).

    rngs: one seeded numpy Generator per run; run i's joints get
      ``U(-noise, noise)`` rad from ``rngs[i]`` at reset (none drawn when ``noise`` is 0).
    command_delay, sensor_delay: latency in ticks (module docstring).
    task: None, or an object with ``inputs(t, q) -> (P, n_in)`` (the network's inputs
      of tick t from the joint angles q) and ``update(t, trunk_qpos (P, 7), on)`` called
      after the physics (e.g. ``ball.BallTask``).
    view: keep ``d``, an ``MjData`` of world 0 with its derived fields, current after
      every tick (the viewer and videos draw it); the forces a viewer applies to it
      (``d.xfrc_applied``, a mouse perturbation) act on world 0 from the next tick.
    """

    def __init__(self, b: SimBinding, ctrl: Controller, noise: float, rngs,
                 command_delay: int = 0, sensor_delay: int = 0, *, task=None,
                 view: bool = False, nthread: int = 1):
        from neuroevo.simulation.backends.cmujoco_parts import Worlds

        self.b, self.ctrl, self.task = b, ctrl, task
        self.cmd_delay, self.sens_delay = check_delay(command_delay), check_delay(sensor_delay)
        self.p = p = len(rngs)
        m, wd = b.model, b.world
        self.w = w = Worlds(m, p, max(1, min(int(nthread), p)), persistent=view)
        w.batch.reset(keyframe=wd.home_key, stage=mujoco.mjtStage.mjSTAGE_NONE)
        if noise > 0:    # the reset rule of every backend, each run's own generator
            for i, rng in enumerate(rngs):
                w.qpos[i, wd.qpos_adr] = ers7.perturbed_joints(
                    w.qpos[i, wd.qpos_adr], rng.uniform(-noise, noise, 12), wd.jnt_range)
        w.qvel[:] = 0.0
        w.batch.forward()
        self.d = mujoco.MjData(m) if view else None
        if self.cmd_delay or self.sens_delay:  # the backends' delay rule (one definition)
            from neuroevo.simulation.dr_latency import DelayLine
            self.cmd_line = DelayLine(w.ctrl[:, b.actuator_id], [self.cmd_delay] * p)
            self.sens_line = DelayLine(w.sensordata[:, b.sensor_adr], [self.sens_delay] * p)
        self.a = np.broadcast_to(ctrl.initial_activation, (p, ctrl.n)).copy()
        self.u = np.zeros((p, len(b.actuator_id)))
        self.k = np.zeros(p, np.int64)          # ticks done, per run
        self.diverged = np.zeros(p, bool)       # the physics went unstable (state reset)
        self._sync()

    def _sync(self):
        if self.d is not None:
            self.w.batch.get_data(0, self.d)

    def pose(self, i: int = 0):
        """(x, y, z, yaw, up_z, fallen) of run i's trunk now (``ers7.observe``, the world
        contract). yaw: heading of the body x axis (rad); up_z: cos of the tilt."""
        o = ers7.observe(self.b.world, self.w.qpos[i], self.w.sensordata[i])
        # ers7.heading's formula in scalar math: numpy's arctan2 differs from libm's in
        # the last bit for some angles, which would move the protocol's recorded speeds
        w, x, y, z = (float(v) for v in o.quat)
        yaw = math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))
        return (float(o.pos[0]), float(o.pos[1]), float(o.pos[2]), yaw,
                float(ers7.up_z(o.quat)), bool(o.fallen))

    def foot_contacts(self, i: int = 0) -> np.ndarray:
        """(4,) bool: run i's foot touch sensors (``ers7.observe``; any contact of the
        foot ball, floor or obstacle, at the last physics step), ers7.LEGS order."""
        return ers7.observe(self.b.world, self.w.qpos[i], self.w.sensordata[i]).contacts.copy()

    def tick(self, ids=None, record: list | None = None):
        """One control tick of runs ``ids`` (default: all), which must all have done the
        same number of ticks: read the sensors, the network tick (float64, run by run),
        the set points, ``n_substeps`` physics steps in one C call; then ``k`` and
        ``diverged``. ``record``: a list of P dicts of lists that get this tick's
        sensors, set points (before the command delay), activations and foot contacts."""
        b, w = self.b, self.w
        ids = np.arange(self.p) if ids is None else np.asarray(ids, np.intp)
        t = int(self.k[ids[0]])
        if (self.k[ids] != t).any():
            raise ValueError(f"runs {ids.tolist()} are at different ticks {self.k[ids].tolist()}")
        s = w.sensordata[:, b.sensor_adr]
        if self.sens_delay:   # reading of tick t - delay (tick 0's before)
            s = self.sens_line.through(t, s).copy()
        x = s if self.task is None else self.task.inputs(t, s)
        for i in ids:
            self.a[i], self.u[i] = controller.tick(self.ctrl, self.a[i], x[i])
        # with a command delay: the set point of tick t - delay (the keyframe ctrl before)
        applied = self.cmd_line.through(t, self.u) if self.cmd_delay else self.u
        w.ctrl[ids[:, None], b.actuator_id] = applied[ids]
        if self.d is not None:
            w.batch.bind("xfrc_applied")[0] = self.d.xfrc_applied
        failed = w.step(ids, b.n_substeps)
        self.k[ids] += 1
        bad = ~w.valid()
        bad[failed] = True
        self.diverged[ids] |= bad[ids]
        if self.task is not None:
            on = np.zeros(self.p, bool)
            on[ids] = True
            self.task.update(t, w.qpos[:, b.world.root_qpos_adr:b.world.root_qpos_adr + 7], on)
        self._sync()
        if record is not None:
            for i in ids:
                rec = record[i]
                rec["sensors"].append(x[i][:len(b.sensor_adr)].copy())
                rec["ctrl"].append(self.u[i].copy())
                rec["activation"].append(self.a[i].copy())
                rec["contact"].append(self.foot_contacts(i))
