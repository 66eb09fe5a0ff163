"""The ERS-7 MJCF (models/ers7*.xml) against the project notes ERS7.md (shared material),
in C MuJoCo (fast).

Covers: names and order, masses, limits, foot radius, OPEN-R sign conventions and
mirror symmetry, the servo calibration (speed / torque limits, 2.2 Hz lag of paper
Fig. 3), standing still for 5 s from ``home``, and clear load errors.
"""
import math

import mujoco
import numpy as np
import pytest

from neuroevo.simulation.envs import ers7
from neuroevo.simulation.envs.ers7 import HOME, JOINT_NAMES, LEGS, MODELS_DIR, SENSOR_NAMES

TMAX = 0.43      # N*m, paper's maximal torque
VMAX = 4.99      # rad/s = 286 deg/s, paper's maximal angular velocity

# ERS7.md software limits, degrees.
SOFT_LIMITS_DEG = {
    ("F", 1): (-115, 130),
    ("H", 1): (-130, 115),
    ("F", 2): (-10, 88),
    ("H", 2): (-10, 88),
    ("F", 3): (-25, 122),
    ("H", 3): (-25, 122),
}


@pytest.fixture(scope="module")
def robot():
    """The bare robot (ers7.xml: no floor), trunk at the origin for kinematics."""
    return mujoco.MjModel.from_xml_path(str(MODELS_DIR / "ers7.xml"))


@pytest.fixture(scope="module")
def scene():
    return mujoco.MjModel.from_xml_path(str(MODELS_DIR / "ers7_scene.xml"))


def held_model(gravity=True):
    """ers7.xml with the trunk welded to the world (freejoint removed): 'held in the air'."""
    spec = mujoco.MjSpec.from_file(str(MODELS_DIR / "ers7.xml"))
    spec.delete(spec.joint("root"))
    for k in list(spec.keys):
        spec.delete(k)
    if not gravity:
        spec.option.gravity = [0.0, 0.0, 0.0]
    return spec.compile()


# ----------------------------------------------------------------------------- structure
def test_total_mass(robot, scene):
    assert 1.60 <= robot.body_mass.sum() <= 1.65
    assert scene.body_mass.sum() == pytest.approx(robot.body_mass.sum())
    trunk = robot.body("trunk")
    assert trunk.mass[0] == pytest.approx(0.613)
    np.testing.assert_allclose(trunk.ipos, [0, 0, -0.02], atol=1e-9)


def test_names_and_order(robot):
    assert robot.nu == 12
    assert tuple(robot.actuator(i).name for i in range(12)) == JOINT_NAMES
    hinges = [robot.joint(i).name for i in range(robot.njnt)
              if robot.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE]
    assert tuple(hinges) == JOINT_NAMES
    assert tuple(robot.sensor(i).name for i in range(12)) == SENSOR_NAMES
    for i, n in enumerate(JOINT_NAMES):
        assert robot.actuator_trnid[i, 0] == robot.joint(n).id
        s = robot.sensor(SENSOR_NAMES[i])
        assert s.type[0] == mujoco.mjtSensor.mjSENS_JOINTPOS
        assert s.objid[0] == robot.joint(n).id
    assert robot.joint("root").type[0] == mujoco.mjtJoint.mjJNT_FREE
    for leg in LEGS:
        robot.sensor(f"{leg}_foot_contact")
        robot.geom(f"{leg}_foot")


def test_limits_match_ers7_md(robot):
    for n in JOINT_NAMES:
        lo, hi = (math.radians(v) for v in SOFT_LIMITS_DEG[(n[1], int(n[-1]))])
        j, a = robot.joint(n), robot.actuator(n)
        assert j.limited[0]
        np.testing.assert_allclose(j.range, [lo, hi], atol=1e-5)
        assert a.ctrllimited[0] and a.forcelimited[0]
        np.testing.assert_allclose(a.ctrlrange, [lo, hi], atol=1e-5)
        np.testing.assert_allclose(a.forcerange, [-TMAX, TMAX])
        # DC-motor torque-speed line: damping = TMAX / VMAX
        assert robot.dof_damping[j.dofadr[0]] == pytest.approx(TMAX / VMAX, rel=1e-4)


def test_foot_radius_and_collision_bits(scene):
    floor = scene.geom("floor")
    for leg in LEGS:
        g = scene.geom(f"{leg}_foot")
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE
        assert g.size[0] == pytest.approx(0.0124)
        assert g.friction[0] >= 1.0
    # No robot geom has a contype bit: the robot never collides with itself.
    robot_geoms = [i for i in range(scene.ngeom) if scene.geom_bodyid[i] != 0]
    assert not scene.geom_contype[robot_geoms].any()
    colliding = [scene.geom(i).name for i in robot_geoms
                 if scene.geom_conaffinity[i] & floor.contype[0]]
    assert sorted(colliding) == sorted(
        [f"{l}_foot" for l in LEGS] + [f"{l}_knee" for l in LEGS] + ["trunk_collision"])


def test_home_keyframe_matches_constants(scene):
    key = scene.key("home")
    np.testing.assert_allclose(key.ctrl, HOME, atol=1e-6)
    np.testing.assert_allclose(key.qpos[7:], HOME, atol=0.05)   # settled under load


def test_obstacles_scene():
    m = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "ers7_obstacles.xml"))
    obs = [i for i in range(m.ngeom) if m.geom(i).name.startswith("obstacle")]
    assert len(obs) >= 10
    x = np.sort(m.geom_pos[obs, 0])
    assert x[0] == pytest.approx(0.3) and x[-1] > 3.0
    assert np.all((np.diff(x) >= 0.25) & (np.diff(x) <= 0.40))
    for i in obs:
        assert m.geom_type[i] == mujoco.mjtGeom.mjGEOM_CAPSULE
        top = m.geom_pos[i, 2] + m.geom_size[i, 0]
        assert 0.01 <= top <= 0.02                 # 1-2 cm high
        # lies along y (across the walking direction +x)
        axis = m.geom_quat[i]
        zaxis = np.zeros(3)
        mujoco.mju_rotVecQuat(zaxis, np.array([0.0, 0.0, 1.0]), axis)
        assert abs(abs(zaxis[1]) - 1.0) < 1e-6


def _open_loop_gait(m, p, seconds):
    """Run a sinusoidal open-loop gait in C MuJoCo from ``home``; returns final trunk x.

    p (18,): frequency Hz; fore (8) and hind (8) parameters (J1 amplitude, J1 offset,
    J3 amplitude, J3 offset from home, J3 phase, J2 amplitude, J2 offset, J2 phase);
    phase of the hind pair. Legs LF, RF in antiphase, LH, RH in antiphase.
    """
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    offs = [0.0, math.pi, p[17], p[17] + math.pi]
    nsub = int(round(0.008 / m.opt.timestep))
    for k in range(int(seconds / 0.008)):
        c = np.zeros(12)
        for i in range(4):
            q = p[1:9] if i < 2 else p[9:17]
            th = 2 * math.pi * p[0] * k * 0.008 + offs[i]
            c[3 * i] = q[1] + q[0] * math.sin(th)
            c[3 * i + 1] = q[6] + q[5] * math.sin(th + q[7])
            c[3 * i + 2] = HOME[2] + q[3] + q[2] * math.sin(th + q[4])
        d.ctrl[:] = np.clip(c, lo, hi)
        for _ in range(nsub):
            mujoco.mj_step(m, d)
    assert d.xmat[m.body("trunk").id][8] > 0.5          # did not fall
    return d.qpos[0]


# A shuffling gait found by a small random search on the flat floor: 3.3 Hz, J1 +-0.13 rad,
# knee lift only +-0.05 rad (feet barely leave the floor); ~20 cm/s on the flat floor.
SHUFFLE = [3.335, 0.127, -0.22, 0.05, 0.004, -1.099, -0.047, -0.122, -0.823, 0.14, -0.365,
           0.05, 0.212, -0.072, 0.03, -0.037, 0.77, 1.963]


def test_obstacles_stop_shuffling(scene):
    """Paper: the low obstacles cannot be overcome by fast tiny steps."""
    obstacles = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "ers7_obstacles.xml"))
    assert _open_loop_gait(scene, SHUFFLE, 4.0) > 0.5           # walks on the flat floor
    assert _open_loop_gait(obstacles, SHUFFLE, 4.0) < 0.3       # stuck at the first obstacle


# ------------------------------------------------------------------------ sign conventions
def _feet(m, q):
    """Foot-ball centres (4, 3) in the trunk frame for joint angles q (12,)."""
    d = mujoco.MjData(m)
    d.qpos[:7] = [0, 0, 0, 1, 0, 0, 0]
    d.qpos[7:] = q
    mujoco.mj_kinematics(m, d)
    return np.array([d.geom_xpos[m.geom(f"{leg}_foot").id] for leg in LEGS])


def _delta(m, joint, angle=0.3, base=None):
    q0 = np.zeros(12) if base is None else np.array(base, float)
    q1 = q0.copy()
    q1[JOINT_NAMES.index(joint)] += angle
    return _feet(m, q1) - _feet(m, q0)


def test_geometry_at_zero(robot):
    f = _feet(robot, np.zeros(12))
    # ERS7.md: J2 -> knee (9 fwd/back, 4.7 out, 69.5 down); knee -> foot (TEK)
    np.testing.assert_allclose(f[0], [0.065 + 0.009 - 0.005, 0.0625 + 0.0047, -0.0695 - 0.0652],
                               atol=1e-6)
    np.testing.assert_allclose(f[2], [-0.065 - 0.009 + 0.0135, 0.0625 + 0.0047, -0.0695 - 0.0663],
                               atol=1e-6)


@pytest.mark.parametrize("leg", LEGS)
def test_j1_sign(robot, leg):
    i = LEGS.index(leg)
    dx = _delta(robot, f"{leg}_j1")[i, 0]
    if leg[1] == "F":
        assert dx > 0.02        # fore leg swings forward
    else:
        assert dx < -0.02       # hind leg swings backward


@pytest.mark.parametrize("leg", LEGS)
def test_j2_sign(robot, leg):
    i = LEGS.index(leg)
    dy = _delta(robot, f"{leg}_j2")[i, 1]
    if leg[0] == "L":
        assert dy > 0.02        # abduction: out, +y for the left legs
    else:
        assert dy < -0.02       # -y for the right legs


@pytest.mark.parametrize("leg", LEGS)
def test_j3_sign(robot, leg):
    i = LEGS.index(leg)
    # from the Sony stance (J3 = 30 deg); at J3 = 0 the hind paw sits 11 deg in front of
    # the knee's vertical and first dips by ~1 mm when swung backward.
    d = _delta(robot, f"{leg}_j3", base=HOME)[i]
    assert d[2] > 0.005         # paw up
    if leg[1] == "F":
        assert d[0] > 0.01      # fore paw forward
    else:
        assert d[0] < -0.01     # hind paw backward
    assert abs(d[1]) < 1e-9     # knee moves the paw in the sagittal plane (J2 = 0)


def test_only_own_leg_moves(robot):
    for n in JOINT_NAMES:
        d = _delta(robot, n)
        others = [k for k in range(4) if LEGS[k] != n[:2]]
        assert np.abs(d[others]).max() < 1e-12


def test_mirror_symmetry(robot):
    rng = np.random.default_rng(0)
    lo, hi = robot.jnt_range[1:, 0], robot.jnt_range[1:, 1]
    for _ in range(5):
        q_fore, q_hind = rng.uniform(lo[:3], hi[:3]), rng.uniform(lo[6:9], hi[6:9])
        f = _feet(robot, np.concatenate([q_fore, q_fore, q_hind, q_hind]))
        for left, right in ((0, 1), (2, 3)):
            np.testing.assert_allclose(f[left] * [1, -1, 1], f[right], atol=1e-9)


# ----------------------------------------------------------------------------------- servo
def _step_response(m, joint_k, target, seconds=0.6):
    """All four joints j{joint_k} stepped 0 -> target from rest; returns (peak |qdot| (4,),
    max |actuator force| over all actuators, final angles (4,))."""
    d = mujoco.MjData(m)
    idx = [3 * i + joint_k - 1 for i in range(4)]
    d.ctrl[idx] = target
    vpeak, fmax = np.zeros(4), 0.0
    for _ in range(int(seconds / m.opt.timestep)):
        mujoco.mj_step(m, d)
        vpeak = np.maximum(vpeak, np.abs(d.qvel[idx]))
        fmax = max(fmax, np.abs(d.actuator_force).max())
    return vpeak, fmax, d.qpos[idx].copy()


@pytest.mark.parametrize("joint_k", [1, 2, 3])
def test_servo_no_load_speed(joint_k):
    """Trunk held, no gravity (no load): a 1.2 rad step peaks within 5 % of 286 deg/s."""
    m = held_model(gravity=False)
    vpeak, fmax, q = _step_response(m, joint_k, 1.2)
    np.testing.assert_allclose(vpeak, VMAX, rtol=0.05)
    assert fmax <= TMAX + 1e-9
    np.testing.assert_allclose(q, 1.2, atol=0.01)


@pytest.mark.parametrize("joint_k,target", [(1, 1.2), (1, -1.2), (3, 1.2)])
def test_servo_with_gravity(joint_k, target):
    """Trunk held in the air, gravity on: the load lowers the speed along the DC torque-speed
    line (v = VMAX * (1 - tau_load / TMAX)); J1 (whole leg) stays within 10 %, the light
    shank (J3) within 5 %; the force limit holds."""
    m = held_model(gravity=True)
    vpeak, fmax, q = _step_response(m, joint_k, target)
    assert np.all(vpeak <= VMAX * 1.05)
    assert np.all(vpeak >= VMAX * (0.95 if joint_k == 3 else 0.90))
    assert fmax <= TMAX + 1e-9
    np.testing.assert_allclose(q, target, atol=0.03)


def test_servo_lags_at_2_2_hz():
    """Paper Fig. 3: a 2.2 Hz, 30 deg sinusoid on J1 is followed with a lag and a smaller
    amplitude (measured: amplitude ratio ~0.85, phase lag ~33 deg)."""
    m = held_model(gravity=True)
    d = mujoco.MjData(m)
    base = np.array(HOME, float)
    d.qpos[:] = base
    d.ctrl[:] = base
    f, amp = 2.2, math.radians(30.0)
    j1 = np.array([0, 3, 6, 9])
    ts, qs, fmax = [], [], 0.0
    for _ in range(int(2.5 / m.opt.timestep)):
        d.ctrl[j1] = base[j1] + amp * math.sin(2 * math.pi * f * d.time)
        mujoco.mj_step(m, d)
        ts.append(d.time)
        qs.append(d.qpos[j1] - base[j1])
        fmax = max(fmax, np.abs(d.actuator_force).max())
    ts, qs = np.array(ts), np.array(qs)
    sel = ts > 1.0                                  # steady state
    t = ts[sel]
    X = np.stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t), np.ones_like(t)], 1)
    coef, *_ = np.linalg.lstsq(X, qs[sel], rcond=None)
    ratio = np.hypot(coef[0], coef[1]) / amp
    lag_deg = np.degrees(np.arctan2(-coef[1], coef[0]))
    assert np.all((ratio > 0.6) & (ratio < 0.95)), ratio
    assert np.all((lag_deg > 15.0) & (lag_deg < 60.0)), lag_deg
    assert fmax <= TMAX + 1e-9


# -------------------------------------------------------------------------------- standing
def test_stands_5s_from_home(scene):
    m = scene
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    z0 = d.qpos[2]
    trunk_contact = m.sensor_adr[m.sensor("trunk_contact").id]
    feet = [m.sensor_adr[m.sensor(f"{l}_foot_contact").id] for l in LEGS]
    for _ in range(int(5.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
        assert d.sensordata[trunk_contact] == 0
    up_z = d.xmat[m.body("trunk").id][8]
    assert up_z > math.cos(math.radians(5.0))
    assert abs(d.qpos[2] - z0) < 0.005
    assert np.hypot(d.qpos[0], d.qpos[1]) < 0.005
    assert np.all(d.sensordata[feet] >= 1)
    assert np.abs(d.qvel).max() < 1e-2
    np.testing.assert_allclose(d.qpos[7:], HOME, atol=0.05)


# ---------------------------------------------------------------------------- load errors
def test_missing_file_error():
    with pytest.raises(FileNotFoundError, match="no_such_robot.xml"):
        ers7.ERS7Env("no_such_robot.xml")


def test_malformed_xml_error(tmp_path):
    bad = tmp_path / "broken_ers7.xml"
    bad.write_text("<mujoco><worldbody><body name='a'><geom type='sphere'</worldbody></mujoco>")
    with pytest.raises(ValueError, match="broken_ers7.xml"):
        ers7.ERS7Env(str(bad))


def test_missing_names_error(tmp_path):
    xml = tmp_path / "not_an_aibo.xml"
    xml.write_text("""<mujoco><worldbody><geom name="floor" type="plane" size="1 1 .1"/>
      <body name="trunk"><freejoint name="root"/><geom type="sphere" size=".1"/>
      <body><joint name="LF_j1"/><geom type="sphere" size=".01"/></body></body>
      </worldbody><actuator><motor joint="LF_j1" name="LF_j1"/></actuator></mujoco>""")
    with pytest.raises(ValueError, match=r"not_an_aibo\.xml.*joints.*LF_j2.*RH_j3"):
        ers7.ERS7Env(str(xml))


# ----------------------------------------------------- servo speed under load
def test_servo_speed_beyond_vmax_follows_dc_line():
    """An aiding load L drives a saturated joint past the no-load speed along the DC
    motor's torque-speed line, v = VMAX (1 + L / TMAX) (the motor brakes); the model's
    documented behaviour beyond 286 deg/s (models/ers7.xml, 'Review')."""
    m = held_model(gravity=False)
    dof = m.jnt_dofadr[m.joint("LF_j1").id]
    for load in (0.0, 0.05):
        d = mujoco.MjData(m)
        d.ctrl[0] = 2.2
        vmax = 0.0
        for _ in range(int(0.25 / m.opt.timestep)):
            d.qfrc_applied[dof] = load
            mujoco.mj_step(m, d)
            vmax = max(vmax, d.qvel[dof])
        assert vmax == pytest.approx(VMAX * (1 + load / TMAX), rel=0.01)


def test_tuned_gait_peak_joint_speed(scene):
    """Committed tuned gait, flat scene, 4 s: J1 is back-driven past VMAX by at most 20 %
    (measured 14-17 %), with the motor braking (net torque against the motion); J2, J3 stay within 2 % of VMAX."""
    from neuroevo.core import controller, export
    from neuroevo.simulation import episode
    c = export.as_controller(ers7.MODELS_DIR.parents[1] / "experiments/results/ers7_tuned.json")
    b = episode.bind_controller(c)
    m = b.model
    ep = episode.Trials(b, c, 0.05, [np.random.default_rng(0)], view=True)
    ep.a = ep.a[0]
    dof = m.jnt_dofadr[m.actuator_trnid[:12, 0]]
    peak = np.zeros(12)
    brake = []   # net motor torque along the motion while overspeeding
    for k in range(500):
        s = ep.d.sensordata[b.sensor_adr]
        ep.a, u = controller.tick(c, ep.a, s)
        ep.d.ctrl[b.actuator_id] = u
        for _ in range(b.n_substeps):
            mujoco.mj_step(m, ep.d)
            v = ep.d.qvel[dof]
            if k >= 125:
                peak = np.maximum(peak, np.abs(v))
                over = np.abs(v) > 1.01 * VMAX
                net = ep.d.actuator_force[:12] + ep.d.qfrc_passive[dof]
                brake.extend(net[over] * np.sign(v[over]))
    assert not ers7.observe(b.world, ep.d.qpos, ep.d.sensordata).fallen
    assert np.mean(brake) < -0.03                 # the load drives, the motor brakes
    j1 = np.arange(0, 12, 3)
    assert peak[j1].max() <= 1.2 * VMAX, peak
    assert np.delete(peak, j1).max() <= 1.02 * VMAX, peak
