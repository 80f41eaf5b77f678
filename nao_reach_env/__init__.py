"""NaoReach: the Nao humanoid's right arm reaching past box obstacles, as a Gymnasium environment.

``import nao_reach_env`` registers ``NaoReachBox-v0``, ``NaoReachBoxSparse-v0`` (the sparse reward)
and ``NaoReachMovingBox-v0``.
"""

import os as _os
import sys as _sys

from gymnasium.envs.registration import register, registry


def _import_pybullet_quietly() -> None:
    """Import pybullet with its build banner discarded, so that a script prints only its own lines.

    The banner is written by C code at import; both standard streams point at the null device
    meanwhile (C's stdio buffers are flushed before they are restored). Import errors still raise.
    """
    if "pybullet" in _sys.modules:
        return
    _sys.stdout.flush()
    _sys.stderr.flush()
    saved = [_os.dup(1), _os.dup(2)]
    devnull = _os.open(_os.devnull, _os.O_WRONLY)
    try:
        _os.dup2(devnull, 1)
        _os.dup2(devnull, 2)
        import pybullet  # noqa: F401
    finally:
        try:
            import ctypes

            ctypes.CDLL(None).fflush(None)
        except (OSError, AttributeError):
            pass
        _os.dup2(saved[0], 1)
        _os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            _os.close(fd)


_import_pybullet_quietly()

from . import kinematics, robot_spec
from .env import NaoReachEnv, NaoReachMovingEnv

__all__ = ["NaoReachEnv", "NaoReachMovingEnv", "kinematics", "robot_spec"]

_DEFAULTS = {
    "n_obstacles": 1,
    "obstacle_half_extent_range_m": (0.02, 0.04),
    "control_dt_s": 0.02,
    "substeps": 2,
    "speed_fraction": 1.0,
    "success_threshold_m": 0.02,
    "reward_type": "dense",
    "terminate_on_collision": True,
}

if "NaoReachBox-v0" not in registry:
    register(
        id="NaoReachBox-v0",
        entry_point="nao_reach_env.env:NaoReachEnv",
        max_episode_steps=100,
        kwargs=dict(_DEFAULTS),
    )
if "NaoReachBoxSparse-v0" not in registry:
    register(
        id="NaoReachBoxSparse-v0",
        entry_point="nao_reach_env.env:NaoReachEnv",
        max_episode_steps=100,
        kwargs={**_DEFAULTS, "reward_type": "sparse"},
    )
if "NaoReachMovingBox-v0" not in registry:
    register(
        id="NaoReachMovingBox-v0",
        entry_point="nao_reach_env.env:NaoReachMovingEnv",
        max_episode_steps=100,
        kwargs={**_DEFAULTS, "obstacle_speed_range_m_s": (0.02, 0.08), "motion": "mixed"},
    )
