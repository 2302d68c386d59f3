"""ORCA (optimal reciprocal collision avoidance): a numba port of the RVO2 library.

Follows RVO2's ``Agent::computeNewVelocity`` and ``linearProgram1/2/3`` (van den Berg,
Guy, Snape, Lin, Manocha; Apache-2.0) in float64: obstacle half-planes first (hard),
then one half-plane per neighbour agent with half the avoidance each, solved by the 2-D
incremental LP in the max-speed disc and, when that is infeasible, by the 3-D LP that
minimises the largest violation of the agent half-planes. Split as RVO2 is: this module is
the agent (`Agent::computeNewVelocity`), `orca_obstacles` the obstacles and their tree,
`orca_lp` the linear programs.

Obstacles go through RVO2's obstacle tree (edges split the same way, neighbours found in
the same order). Deviations from RVO2, both outside its defined behaviour: agent neighbours
are found by brute force, so agents at exactly equal distances are ranked by index rather
than kd-tree order; and two agents at exactly the same place and velocity are pushed apart
along +-x by index instead of producing NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .orca_lp import RVO_EPSILON, _det, _lp2, _lp3
from .orca_obstacles import Obstacles, OrcaError, _as_float_array, _insert_sorted, _obstacle_neighbors

__all__ = [
    "RVO_EPSILON",
    "AgentArrays",
    "Obstacles",
    "OrcaError",
    "orca_velocities",
    "orca_velocities_with_stats",
]


@dataclass(frozen=True)
class AgentArrays:
    """Per-agent ORCA parameters, each of shape (A,); checked and converted on construction."""

    radius_m: np.ndarray
    max_speed_mps: np.ndarray
    neighbor_dist_m: np.ndarray
    max_neighbors: np.ndarray  # int64
    time_horizon_s: np.ndarray
    time_horizon_obst_s: np.ndarray
    active: np.ndarray  # bool; False: seen by others, velocity returned unchanged

    def __post_init__(self) -> None:
        count = np.shape(self.radius_m)
        if len(count) != 1:
            raise OrcaError(f"radius_m must be 1-D, got shape {count}")
        for name, low, strict in (
            ("radius_m", 0.0, True),
            ("max_speed_mps", 0.0, False),
            ("neighbor_dist_m", 0.0, False),
            ("time_horizon_s", 0.0, True),
            ("time_horizon_obst_s", 0.0, True),
        ):
            values = _as_float_array(name, getattr(self, name), count)
            bad = values <= low if strict else values < low
            if np.any(bad):
                relation = ">" if strict else ">="
                raise OrcaError(f"{name} must be {relation} {low}, got {values[bad][0]}")
            object.__setattr__(self, name, values)
        neighbors = np.asarray(self.max_neighbors)
        if neighbors.shape != count or not np.all(neighbors == np.round(neighbors)):
            raise OrcaError(f"max_neighbors must be integers of shape {count}")
        if np.any(neighbors < 0):
            raise OrcaError(f"max_neighbors must be >= 0, got {neighbors.min()}")
        object.__setattr__(self, "max_neighbors", np.ascontiguousarray(neighbors, np.int64))
        active = np.asarray(self.active)
        if active.shape != count or active.dtype != np.bool_:
            raise OrcaError(f"active must be a bool array of shape {count}")
        object.__setattr__(self, "active", np.ascontiguousarray(active))

    @property
    def count(self) -> int:
        return int(self.radius_m.shape[0])


def orca_velocities(
    positions: np.ndarray,
    velocities: np.ndarray,
    pref_velocities: np.ndarray,
    agents: AgentArrays,
    obstacles: Obstacles,
    dt_s: float,
) -> np.ndarray:
    """New velocities (A, 2) from one shared snapshot (RVO2's doStep before the position update)."""
    return orca_velocities_with_stats(
        positions, velocities, pref_velocities, agents, obstacles, dt_s
    )[0]


def orca_velocities_with_stats(
    positions: np.ndarray,
    velocities: np.ndarray,
    pref_velocities: np.ndarray,
    agents: AgentArrays,
    obstacles: Obstacles,
    dt_s: float,
) -> tuple[np.ndarray, int]:
    """As orca_velocities, plus how many agents needed the 3-D LP fallback this step."""
    shape = (agents.count, 2)
    positions = _as_float_array("positions", positions, shape)
    velocities = _as_float_array("velocities", velocities, shape)
    pref_velocities = _as_float_array("pref_velocities", pref_velocities, shape)
    if not (np.isfinite(dt_s) and dt_s > 0.0):
        raise OrcaError(f"dt_s must be finite and > 0, got {dt_s}")
    new_velocities = np.empty(shape)
    num_lp3 = _step(
        positions, velocities, pref_velocities,
        agents.radius_m, agents.max_speed_mps, agents.neighbor_dist_m, agents.max_neighbors,
        agents.time_horizon_s, agents.time_horizon_obst_s, agents.active,
        obstacles.point, obstacles.unit_dir, obstacles.next_index, obstacles.prev_index,
        obstacles.is_convex, obstacles.tree_vertex, obstacles.tree_left, obstacles.tree_right,
        float(dt_s), new_velocities,
    )  # fmt: skip
    return new_velocities, int(num_lp3)


@njit(cache=True)
def _leg(
    rel_x: float, rel_y: float, leg: float, radius: float, dist_sq: float, sign: float
) -> tuple[float, float]:
    """Leg direction tangent to the disc at rel (sign +1 left, -1 right)."""
    return (
        (rel_x * leg - sign * rel_y * radius) / dist_sq,
        (sign * rel_x * radius + rel_y * leg) / dist_sq,
    )


@njit(cache=True)
def _push(
    lp: np.ndarray, ld: np.ndarray, n: int, px: float, py: float, dx: float, dy: float
) -> int:
    lp[n, 0], lp[n, 1], ld[n, 0], ld[n, 1] = px, py, dx, dy
    return n + 1


@njit(cache=True)
def _obstacle_lines(
    pos_x: float, pos_y: float, vel_x: float, vel_y: float, radius: float, tau_obst: float,
    order: np.ndarray, num_order: int, opt: np.ndarray, odir: np.ndarray, onext: np.ndarray,
    oprev: np.ndarray, oconvex: np.ndarray, lp: np.ndarray, ld: np.ndarray,
) -> int:
    """RVO2's obstacle ORCA lines for the obstacle edges order[:num_order]; returns the count."""
    inv_tau = 1.0 / tau_obst
    radius_sq = radius * radius
    n = 0
    for k in range(num_order):
        o1 = order[k]
        o2 = onext[o1]
        r1x, r1y = opt[o1, 0] - pos_x, opt[o1, 1] - pos_y
        r2x, r2y = opt[o2, 0] - pos_x, opt[o2, 1] - pos_y
        covered = False  # by an earlier obstacle line
        for j in range(n):
            if (_det(inv_tau * r1x - lp[j, 0], inv_tau * r1y - lp[j, 1], ld[j, 0], ld[j, 1])
                    - inv_tau * radius >= -RVO_EPSILON
                    and _det(inv_tau * r2x - lp[j, 0], inv_tau * r2y - lp[j, 1], ld[j, 0], ld[j, 1])
                    - inv_tau * radius >= -RVO_EPSILON):  # fmt: skip
                covered = True
                break
        if covered:
            continue
        dist_sq1 = r1x * r1x + r1y * r1y
        dist_sq2 = r2x * r2x + r2y * r2y
        ox, oy = opt[o2, 0] - opt[o1, 0], opt[o2, 1] - opt[o1, 1]
        s = (-r1x * ox - r1y * oy) / (ox * ox + oy * oy)
        dist_sq_line = (-r1x - s * ox) ** 2 + (-r1y - s * oy) ** 2
        # Collisions: with the left vertex, the right vertex, or the segment.
        if s < 0.0 and dist_sq1 <= radius_sq:
            if oconvex[o1]:
                norm = np.sqrt(dist_sq1)
                n = _push(lp, ld, n, 0.0, 0.0, -r1y / norm, r1x / norm)
            continue
        if s > 1.0 and dist_sq2 <= radius_sq:
            # Skip if non-convex or if the neighbouring edge takes care of it.
            if oconvex[o2] and _det(r2x, r2y, odir[o2, 0], odir[o2, 1]) >= 0.0:
                norm = np.sqrt(dist_sq2)
                n = _push(lp, ld, n, 0.0, 0.0, -r2y / norm, r2x / norm)
            continue
        if 0.0 <= s <= 1.0 and dist_sq_line <= radius_sq:
            n = _push(lp, ld, n, 0.0, 0.0, -odir[o1, 0], -odir[o1, 1])
            continue
        # No collision: legs; seen obliquely, both legs come from one vertex.
        if s < 0.0 and dist_sq_line <= radius_sq:
            if not oconvex[o1]:
                continue
            o2 = o1
            leg1 = np.sqrt(dist_sq1 - radius_sq)
            llx, lly = _leg(r1x, r1y, leg1, radius, dist_sq1, 1.0)
            rlx, rly = _leg(r1x, r1y, leg1, radius, dist_sq1, -1.0)
        elif s > 1.0 and dist_sq_line <= radius_sq:
            if not oconvex[o2]:
                continue
            o1 = o2
            leg2 = np.sqrt(dist_sq2 - radius_sq)
            llx, lly = _leg(r2x, r2y, leg2, radius, dist_sq2, 1.0)
            rlx, rly = _leg(r2x, r2y, leg2, radius, dist_sq2, -1.0)
        else:  # usual situation; at a non-convex vertex the leg extends the cut-off line
            if oconvex[o1]:
                llx, lly = _leg(r1x, r1y, np.sqrt(dist_sq1 - radius_sq), radius, dist_sq1, 1.0)
            else:
                llx, lly = -odir[o1, 0], -odir[o1, 1]
            if oconvex[o2]:
                rlx, rly = _leg(r2x, r2y, np.sqrt(dist_sq2 - radius_sq), radius, dist_sq2, -1.0)
            else:
                rlx, rly = odir[o1, 0], odir[o1, 1]
        # A leg pointing into the neighbouring edge becomes that edge ("foreign" leg).
        left_neighbor = oprev[o1]
        left_foreign = False
        right_foreign = False
        if oconvex[o1] and _det(llx, lly, -odir[left_neighbor, 0], -odir[left_neighbor, 1]) >= 0.0:
            llx, lly = -odir[left_neighbor, 0], -odir[left_neighbor, 1]
            left_foreign = True
        if oconvex[o2] and _det(rlx, rly, odir[o2, 0], odir[o2, 1]) <= 0.0:
            rlx, rly = odir[o2, 0], odir[o2, 1]
            right_foreign = True
        lcx, lcy = inv_tau * (opt[o1, 0] - pos_x), inv_tau * (opt[o1, 1] - pos_y)
        rcx, rcy = inv_tau * (opt[o2, 0] - pos_x), inv_tau * (opt[o2, 1] - pos_y)
        cvx, cvy = rcx - lcx, rcy - lcy
        same = o1 == o2
        t = 0.5 if same else ((vel_x - lcx) * cvx + (vel_y - lcy) * cvy) / (cvx * cvx + cvy * cvy)
        t_left = (vel_x - lcx) * llx + (vel_y - lcy) * lly
        t_right = (vel_x - rcx) * rlx + (vel_y - rcy) * rly
        if (t < 0.0 and t_left < 0.0) or (same and t_left < 0.0 and t_right < 0.0):
            wx, wy = vel_x - lcx, vel_y - lcy  # project on the left cut-off circle
            norm = np.hypot(wx, wy)
            wx, wy = wx / norm, wy / norm
            n = _push(lp, ld, n, lcx + radius * inv_tau * wx, lcy + radius * inv_tau * wy, wy, -wx)
            continue
        if t > 1.0 and t_right < 0.0:
            wx, wy = vel_x - rcx, vel_y - rcy  # project on the right cut-off circle
            norm = np.hypot(wx, wy)
            wx, wy = wx / norm, wy / norm
            n = _push(lp, ld, n, rcx + radius * inv_tau * wx, rcy + radius * inv_tau * wy, wy, -wx)
            continue
        # Project on the left leg, the right leg or the cut-off line, whichever is closest.
        inf = np.inf
        dist_cutoff = inf
        if not (t < 0.0 or t > 1.0 or same):
            dist_cutoff = (vel_x - lcx - t * cvx) ** 2 + (vel_y - lcy - t * cvy) ** 2
        dist_left = inf
        if t_left >= 0.0:
            dist_left = (vel_x - lcx - t_left * llx) ** 2 + (vel_y - lcy - t_left * lly) ** 2
        dist_right = inf
        if t_right >= 0.0:
            dist_right = (vel_x - rcx - t_right * rlx) ** 2 + (vel_y - rcy - t_right * rly) ** 2
        if dist_cutoff <= dist_left and dist_cutoff <= dist_right:
            dx, dy = -odir[o1, 0], -odir[o1, 1]
            cx, cy = lcx, lcy
        elif dist_left <= dist_right:
            if left_foreign:
                continue
            dx, dy = llx, lly
            cx, cy = lcx, lcy
        else:
            if right_foreign:
                continue
            dx, dy = -rlx, -rly
            cx, cy = rcx, rcy
        n = _push(lp, ld, n, cx - radius * inv_tau * dy, cy + radius * inv_tau * dx, dx, dy)
    return n


@njit(cache=True)
def _step(
    pos: np.ndarray, vel: np.ndarray, pref: np.ndarray, radius: np.ndarray,
    max_speed: np.ndarray, neighbor_dist: np.ndarray, max_neighbors: np.ndarray,
    tau: np.ndarray, tau_obst: np.ndarray, active: np.ndarray, opt: np.ndarray,
    odir: np.ndarray, onext: np.ndarray, oprev: np.ndarray, oconvex: np.ndarray,
    tree_vertex: np.ndarray, tree_left: np.ndarray, tree_right: np.ndarray, dt: float,
    new_vel: np.ndarray,
) -> int:
    """ORCA for every active agent from one snapshot; returns how many needed the 3-D LP."""
    num_agents = pos.shape[0]
    num_vertices = opt.shape[0]
    max_k = 0
    for a in range(num_agents):
        max_k = max(max_k, min(max_neighbors[a], num_agents - 1))
    lp = np.empty((num_vertices + max_k, 2))
    ld = np.empty((num_vertices + max_k, 2))
    proj_p = np.empty_like(lp)
    proj_d = np.empty_like(ld)
    obst_dist = np.empty(num_vertices)
    obst_order = np.empty(num_vertices, dtype=np.int64)
    stack = np.empty(2 * num_vertices + 2, dtype=np.int64)
    nb_dist = np.empty(max(max_k, 1))
    nb_index = np.empty(max(max_k, 1), dtype=np.int64)
    inv_dt = 1.0 / dt
    num_lp3 = 0
    for a in range(num_agents):
        if not active[a]:
            new_vel[a, 0], new_vel[a, 1] = vel[a, 0], vel[a, 1]
            continue
        px, py, vx, vy, ra = pos[a, 0], pos[a, 1], vel[a, 0], vel[a, 1], radius[a]
        range_sq = (tau_obst[a] * max_speed[a] + ra) ** 2
        num_obst = _obstacle_neighbors(px, py, range_sq, opt, onext, tree_vertex, tree_left,
                                       tree_right, stack, obst_dist, obst_order)  # fmt: skip
        n = _obstacle_lines(px, py, vx, vy, ra, tau_obst[a], obst_order, num_obst,
                            opt, odir, onext, oprev, oconvex, lp, ld)  # fmt: skip
        num_obst_lines = n
        # The k nearest agents within neighbor_dist (the range shrinks once the list is full).
        k = min(max_neighbors[a], num_agents - 1)
        num_nb = 0
        range_sq = neighbor_dist[a] ** 2
        for b in range(num_agents if k > 0 else 0):
            if b == a:
                continue
            dist_sq = (px - pos[b, 0]) ** 2 + (py - pos[b, 1]) ** 2
            if dist_sq < range_sq:
                num_nb = _insert_sorted(nb_dist, nb_index, num_nb, k, dist_sq, b)
                if num_nb == k:
                    range_sq = nb_dist[k - 1]
        inv_tau = 1.0 / tau[a]
        for m in range(num_nb):
            b = nb_index[m]
            rel_px, rel_py = pos[b, 0] - px, pos[b, 1] - py
            rel_vx, rel_vy = vx - vel[b, 0], vy - vel[b, 1]
            dist_sq = rel_px * rel_px + rel_py * rel_py
            combined = ra + radius[b]
            combined_sq = combined * combined
            if dist_sq > combined_sq:  # no collision
                wx, wy = rel_vx - inv_tau * rel_px, rel_vy - inv_tau * rel_py
                w_len_sq = wx * wx + wy * wy
                dot = wx * rel_px + wy * rel_py
                if dot < 0.0 and dot * dot > combined_sq * w_len_sq:
                    w_len = np.sqrt(w_len_sq)  # project on the cut-off circle
                    ux, uy = wx / w_len, wy / w_len
                    dx, dy = uy, -ux
                    scale = combined * inv_tau - w_len
                    ux, uy = scale * ux, scale * uy
                else:  # project on the legs
                    leg = np.sqrt(dist_sq - combined_sq)
                    if _det(rel_px, rel_py, wx, wy) > 0.0:
                        dx, dy = _leg(rel_px, rel_py, leg, combined, dist_sq, 1.0)
                    else:
                        dx, dy = _leg(rel_px, rel_py, leg, combined, dist_sq, -1.0)
                        dx, dy = -dx, -dy
                    proj = rel_vx * dx + rel_vy * dy
                    ux, uy = proj * dx - rel_vx, proj * dy - rel_vy
            else:  # collision: cut-off circle of the time step
                wx, wy = rel_vx - inv_dt * rel_px, rel_vy - inv_dt * rel_py
                w_len = np.hypot(wx, wy)
                if w_len > 0.0:
                    wx, wy = wx / w_len, wy / w_len
                else:  # coincident with equal velocities: separate along x by index
                    wx, wy = (1.0 if a > b else -1.0), 0.0
                dx, dy = wy, -wx
                scale = combined * inv_dt - w_len
                ux, uy = scale * wx, scale * wy
            n = _push(lp, ld, n, vx + 0.5 * ux, vy + 0.5 * uy, dx, dy)
        fail, rx, ry = _lp2(lp, ld, n, max_speed[a], pref[a, 0], pref[a, 1], False)
        if fail < n:
            num_lp3 += 1
            rx, ry = _lp3(lp, ld, n, num_obst_lines, fail, max_speed[a], rx, ry, proj_p, proj_d)
        new_vel[a, 0], new_vel[a, 1] = rx, ry
    return num_lp3
