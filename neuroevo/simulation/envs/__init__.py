"""Environments. ``ers7``: the Sony Aibo ERS-7 in MuJoCo MJX (models/ers7*.xml)."""
from neuroevo.simulation.envs.ers7 import (
    CONTROL_HZ,
    HOME,
    JOINT_NAMES,
    LEGS,
    MODELS_DIR,
    OUTPUT_SCALE,
    SENSOR_NAMES,
    EnvState,
    ERS7Env,
    default_io,
    fall_check,
    foot_contacts,
)

__all__ = [
    "CONTROL_HZ", "HOME", "JOINT_NAMES", "LEGS", "MODELS_DIR", "OUTPUT_SCALE",
    "SENSOR_NAMES", "EnvState", "ERS7Env", "default_io", "fall_check",
    "foot_contacts",
]
