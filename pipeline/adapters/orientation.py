"""Sensor orientation: rotate a sensor's x, y, z into vehicle axes and remove gravity.

Pure numerics (no I/O). Vehicle axes: x longitudinal (forward), y lateral (left), z vertical
(up), right-handed. A map names the sensor's axes as channels ``sensor_acc_{x,y,z}_m_s2`` and
optionally ``sensor_gyro_{x,y,z}_rad_s``; the ``orientation`` block gives the rotation (an axis
map such as ``{longitudinal: -y, lateral: x, vertical: z}``, a 3x3 matrix, or ``auto``) and the
output channels are ``body_{longitudinal,lateral,vertical}_acc_m_s2`` and
``body_{roll,pitch,yaw}_rate_rad_s``.

``auto`` finds the vertical from the mean specific force (an accelerometer at rest or in
steady running measures +g upwards) and the longitudinal axis as the horizontal direction
whose acceleration best follows the speed's derivative (traction and braking), with its sign.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

STANDARD_GRAVITY_M_S2 = 9.80665
SENSOR_ACC = ("sensor_acc_x_m_s2", "sensor_acc_y_m_s2", "sensor_acc_z_m_s2")
SENSOR_GYRO = ("sensor_gyro_x_rad_s", "sensor_gyro_y_rad_s", "sensor_gyro_z_rad_s")
BODY_ACC = ("body_longitudinal_acc_m_s2", "body_lateral_acc_m_s2", "body_vertical_acc_m_s2")
BODY_GYRO = ("body_roll_rate_rad_s", "body_pitch_rate_rad_s", "body_yaw_rate_rad_s")
_ROLES = ("longitudinal", "lateral", "vertical")


@dataclass(frozen=True)
class OrientationSpec:
    """``orientation`` of a channel map: exactly one of ``axes``, ``matrix`` and ``auto``.

    ``axes``: vehicle role -> signed sensor axis (``-y``); ``matrix``: rows are the vehicle
    x, y, z axes in sensor coordinates; ``remove_gravity`` subtracts gravity from the vertical
    (``STANDARD_GRAVITY_M_S2`` with a given rotation; the measured mean magnitude with ``auto``).
    ``auto`` needs the whole record, so only recording maps take it.
    """

    axes: dict[str, str] = field(default_factory=dict)
    matrix: list[list[float]] = field(default_factory=list)
    auto: bool = False
    remove_gravity: bool = True

    def __post_init__(self):
        if sum([bool(self.axes), bool(self.matrix), self.auto]) != 1:
            raise ValueError("orientation: give exactly one of axes, matrix and auto: true")
        if self.axes:
            rotation_from_axes(self.axes)
        if self.matrix:
            check_rotation(np.asarray(self.matrix, dtype=float))


def check_rotation(R: np.ndarray) -> np.ndarray:
    """``R`` if it is a proper rotation (orthonormal, det +1, to 1e-6), else ValueError."""
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError(f"orientation: not a rotation matrix (orthonormal, det +1): {R.tolist()}")
    return R


def rotation_from_axes(axes: dict[str, str]) -> np.ndarray:
    """Rotation from a signed axis map, e.g. ``{longitudinal: -y, lateral: x, vertical: z}``."""
    if set(axes) != set(_ROLES):
        raise ValueError(f"orientation.axes: give {', '.join(_ROLES)} (got {', '.join(sorted(axes))})")
    R = np.zeros((3, 3))
    for i, role in enumerate(_ROLES):
        text = str(axes[role]).strip()
        sign, axis = (-1.0, text[1:]) if text.startswith("-") else (1.0, text.lstrip("+"))
        if axis not in ("x", "y", "z"):
            raise ValueError(f"orientation.axes.{role}: {text!r} is not x, y or z with an optional sign")
        R[i, "xyz".index(axis)] = sign
    return check_rotation(R)


def auto_rotation(acc: np.ndarray, speed_m_s: np.ndarray, dt_s: float) -> np.ndarray:
    """Rotation sensor -> vehicle from the data (see the module docstring).

    Parameters
    ----------
    acc : (n, 3) specific force in sensor axes, gravity included [m/s^2]
    speed_m_s : (n,) ground speed at the same samples [m/s]
    dt_s : sample interval [s]
    """
    ok = np.isfinite(acc).all(axis=1) & np.isfinite(speed_m_s)
    acc, v = acc[ok], speed_m_s[ok]
    g = acc.mean(axis=0)
    if np.linalg.norm(g) < 0.5 * STANDARD_GRAVITY_M_S2:
        raise ValueError(f"orientation auto: the mean acceleration {np.linalg.norm(g):.2f} m/s^2 is not gravity "
                         "(is gravity already removed? give axes or a matrix)")
    up = g / np.linalg.norm(g)
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    horizontal = (acc - g) @ np.column_stack([e1, e2])           # (n, 2) in the horizontal plane
    dv = np.gradient(v, dt_s)                                      # the train's longitudinal acceleration
    w, *_ = np.linalg.lstsq(horizontal, dv, rcond=None)
    if np.std(dv) < 0.02 or np.linalg.norm(w) < 1e-6:
        raise ValueError("orientation auto: the speed hardly changes, so traction/braking cannot show the "
                         "longitudinal axis; give axes or a matrix")
    fwd = (w[0] * e1 + w[1] * e2) / np.linalg.norm(w)
    left = np.cross(up, fwd)
    return check_rotation(np.vstack([fwd, left, up]))


def apply_orientation(frame: pd.DataFrame, spec: OrientationSpec, dt_s: float) -> tuple[pd.DataFrame, np.ndarray]:
    """Sensor-axis channels of ``frame`` rotated into vehicle axes (and gravity removed).

    Returns the new frame (``sensor_*`` replaced by ``body_*``) and the rotation used.
    """
    if not all(c in frame for c in SENSOR_ACC):
        raise ValueError(f"orientation needs the channels {', '.join(SENSOR_ACC)}")
    acc = frame[list(SENSOR_ACC)].to_numpy(float)
    if spec.auto:
        if "speed_m_s" not in frame:
            raise ValueError("orientation auto needs a speed (column, or GNSS in a recording)")
        R = auto_rotation(acc, frame["speed_m_s"].to_numpy(float), dt_s)
    else:
        R = rotation_from_axes(spec.axes) if spec.axes else np.asarray(spec.matrix, dtype=float)
    body = acc @ R.T
    if spec.remove_gravity:  # an accelerometer measures +g upwards (specific force)
        body[:, 2] -= float(np.linalg.norm(np.nanmean(acc, axis=0))) if spec.auto else STANDARD_GRAVITY_M_S2
    out = frame.drop(columns=[c for c in SENSOR_ACC + SENSOR_GYRO if c in frame])
    for name, col in zip(BODY_ACC, body.T):
        out[name] = col
    if all(c in frame for c in SENSOR_GYRO):
        for name, col in zip(BODY_GYRO, (frame[list(SENSOR_GYRO)].to_numpy(float) @ R.T).T):
            out[name] = col
    return out, R
