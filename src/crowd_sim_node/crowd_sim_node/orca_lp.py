"""RVO2's linear programs (``linearProgram1/2/3``) for ORCA, in float64 under numba.

lp1 solves along one half-plane's line within the max-speed disc, lp2 is the incremental 2-D
program over the half-planes, and lp3 the 3-D program that, when lp2 is infeasible, minimises
the largest violation of the agent half-planes (the obstacle ones stay hard).
"""

from __future__ import annotations

import numpy as np
from numba import njit

RVO_EPSILON = 1e-5


@njit(cache=True)
def _det(ax: float, ay: float, bx: float, by: float) -> float:
    return ax * by - ay * bx


@njit(cache=True)
def _lp1(
    lp: np.ndarray, ld: np.ndarray, line_no: int, radius: float, opt_x: float, opt_y: float,
    direction_opt: bool,
) -> tuple[bool, float, float]:
    """1-D LP on line line_no under lines [0, line_no) and the disc; (ok, x, y)."""
    px, py, dx, dy = lp[line_no, 0], lp[line_no, 1], ld[line_no, 0], ld[line_no, 1]
    dot = px * dx + py * dy
    discriminant = dot * dot + radius * radius - (px * px + py * py)
    if discriminant < 0.0:
        return False, 0.0, 0.0  # the max-speed disc fully invalidates this line
    sqrt_disc = np.sqrt(discriminant)
    t_left = -dot - sqrt_disc
    t_right = -dot + sqrt_disc
    for i in range(line_no):
        denominator = _det(dx, dy, ld[i, 0], ld[i, 1])
        numerator = _det(ld[i, 0], ld[i, 1], px - lp[i, 0], py - lp[i, 1])
        if abs(denominator) <= RVO_EPSILON:  # (almost) parallel
            if numerator < 0.0:
                return False, 0.0, 0.0
            continue
        t = numerator / denominator
        if denominator >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return False, 0.0, 0.0
    if direction_opt:
        t = t_right if opt_x * dx + opt_y * dy > 0.0 else t_left
    else:
        t = min(max(dx * (opt_x - px) + dy * (opt_y - py), t_left), t_right)
    return True, px + t * dx, py + t * dy


@njit(cache=True)
def _lp2(
    lp: np.ndarray, ld: np.ndarray, num_lines: int, radius: float, opt_x: float, opt_y: float,
    direction_opt: bool,
) -> tuple[int, float, float]:
    """2-D incremental LP in the disc; (index of the failing line or num_lines, x, y)."""
    if direction_opt:  # opt is a unit vector here
        rx, ry = opt_x * radius, opt_y * radius
    elif opt_x * opt_x + opt_y * opt_y > radius * radius:
        norm = np.hypot(opt_x, opt_y)
        rx, ry = opt_x / norm * radius, opt_y / norm * radius
    else:
        rx, ry = opt_x, opt_y
    for i in range(num_lines):
        if _det(ld[i, 0], ld[i, 1], lp[i, 0] - rx, lp[i, 1] - ry) > 0.0:
            ok, x, y = _lp1(lp, ld, i, radius, opt_x, opt_y, direction_opt)
            if not ok:
                return i, rx, ry  # keep the last feasible result
            rx, ry = x, y
    return num_lines, rx, ry


@njit(cache=True)
def _lp3(
    lp: np.ndarray, ld: np.ndarray, num_lines: int, num_obst_lines: int, begin_line: int,
    radius: float, rx: float, ry: float, proj_p: np.ndarray, proj_d: np.ndarray,
) -> tuple[float, float]:
    """3-D LP: minimise the largest violation of the agent lines, obstacle lines stay hard."""
    distance = 0.0
    for i in range(begin_line, num_lines):
        dix, diy = ld[i, 0], ld[i, 1]
        if _det(dix, diy, lp[i, 0] - rx, lp[i, 1] - ry) <= distance:
            continue
        proj_p[:num_obst_lines] = lp[:num_obst_lines]
        proj_d[:num_obst_lines] = ld[:num_obst_lines]
        num_proj = num_obst_lines
        for j in range(num_obst_lines, i):
            djx, djy = ld[j, 0], ld[j, 1]
            determinant = _det(dix, diy, djx, djy)
            if abs(determinant) <= RVO_EPSILON:  # parallel
                if dix * djx + diy * djy > 0.0:
                    continue  # same direction
                px = 0.5 * (lp[i, 0] + lp[j, 0])
                py = 0.5 * (lp[i, 1] + lp[j, 1])
            else:
                s = _det(djx, djy, lp[i, 0] - lp[j, 0], lp[i, 1] - lp[j, 1]) / determinant
                px = lp[i, 0] + s * dix
                py = lp[i, 1] + s * diy
            nx, ny = djx - dix, djy - diy
            norm = np.hypot(nx, ny)
            proj_p[num_proj, 0], proj_p[num_proj, 1] = px, py
            proj_d[num_proj, 0], proj_d[num_proj, 1] = nx / norm, ny / norm
            num_proj += 1
        fail, x, y = _lp2(proj_p, proj_d, num_proj, radius, -diy, dix, True)
        if fail >= num_proj:  # else floating-point trouble: keep the current result
            rx, ry = x, y
        distance = _det(dix, diy, lp[i, 0] - rx, lp[i, 1] - ry)
    return rx, ry
