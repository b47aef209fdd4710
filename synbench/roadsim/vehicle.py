"""Kinematic bicycle driven by a curvature command, with first-order steering lag, and the crash rule.

All functions work on (N,) arrays, one entry per car; arc_step and wrap_angle also on scalars, with
the same floats (sim.replay drives its cars and data.gpl its recovery snippets with them).
"""
from __future__ import annotations

import numpy as np


def steer_step(delta: np.ndarray, kappa_cmd: np.ndarray, dt: float, wheelbase: float, max_steer: float,
               tau: float) -> np.ndarray:
    """New tyre angle (rad): the commanded angle arctan(L kappa_cmd), clipped to +-max_steer, through a
    first-order lag of time constant tau (s), integrated exactly for a command held over dt."""
    target = np.clip(np.arctan(wheelbase * np.asarray(kappa_cmd, np.float64)), -max_steer, max_steer)
    a = 1.0 - np.exp(-dt / tau) if tau > 0 else 1.0
    return delta + (target - delta) * a


def arc_step(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, kappa: np.ndarray, dist: np.ndarray):
    """Pose (x m, y m, yaw rad) after ``dist`` m along a circular arc of curvature kappa (1/m): exact, any
    kappa (incl. 0). Arrays (N,) or scalars, broadcast; a scalar gives the same float as a 1-element array.

    Uses sin(k l)/k and (1 - cos(k l))/k written with the half-angle so kappa -> 0 is smooth (the
    difference form (sin(yaw + k l) - sin(yaw)) / k loses digits as k -> 0: up to 5e-10 m at 500 m).
    """
    dpsi = kappa * dist
    half = dpsi / 2
    # chord length 2 sin(half)/kappa = dist * sinc(half / pi), taken along the mid-arc heading
    chord = dist * np.sinc(half / np.pi)
    mid = yaw + half
    return x + chord * np.cos(mid), y + chord * np.sin(mid), yaw + dpsi


def steering_angle(kappa: np.ndarray, wheelbase_v: float, steering_ratio: float) -> np.ndarray:
    """Steering-wheel angle alpha = S_v * arctan(L_v * kappa), rad (docs/science.md §4; VISTA L_v 2.78 m, S_v 14.7)."""
    return steering_ratio * np.arctan(wheelbase_v * np.asarray(kappa, np.float64))


def crashed(lateral_offset: np.ndarray, heading_error: np.ndarray, road_width: float,
            max_heading: float) -> np.ndarray:
    """docs/science.md §5 crash rule: |lateral offset| > road_width / 2 or |heading error| > max_heading (pi/10)."""
    return (np.abs(lateral_offset) > road_width / 2) | (np.abs(heading_error) > max_heading)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angle(s) (rad) wrapped into [-pi, pi): +pi maps to -pi. For |a| < 4 - pi = 0.858 rad (every
    heading error before a crash) it gives the same float as the (-pi, pi] form pi - ((pi - a) mod 2 pi);
    beyond, the two may differ in the last bit of |a| + pi, and at exactly +-pi by 2 pi."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
