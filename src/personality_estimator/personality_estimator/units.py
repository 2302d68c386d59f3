"""The one conversion from the paper's units to SI, and the world constants derived from it.

The paper states every distance in "paper units" with a body radius r = 5. We keep its
ratios and fix the body radius at 0.3 m (REP 103: metres, seconds, radians), so one paper
unit is 0.06 m. Every distance-based constant of the method goes through `paper_to_m`.
"""

from __future__ import annotations

BODY_RADIUS_PAPER = 5.0
BODY_RADIUS_M = 0.3
METRES_PER_PAPER_UNIT = BODY_RADIUS_M / BODY_RADIUS_PAPER


def paper_to_m(length_paper: float) -> float:
    """A paper-unit length in metres."""
    return length_paper * METRES_PER_PAPER_UNIT


def paper_sq_to_m2(area_paper: float) -> float:
    """A paper-unit squared length (the cost terms use squared distances) in m^2."""
    return area_paper * METRES_PER_PAPER_UNIT**2


DT_S = 0.25                                  # simulation step (RVO2 reference examples)
D_H_M = paper_to_m(100.0)                    # human sensing range d_H = 20 r
D_R_M = paper_to_m(200.0)                    # robot sensing range d_R = 40 r
INTERACTION_DISTANCE_M = 0.3 * D_H_M         # two agents closer than this interact
COLLISION_DISTANCE_M = 2.0 * BODY_RADIUS_M   # centre distance <= this is a collision
D_SAFE_M = 3.0 * BODY_RADIUS_M               # settled: C_coll is ~0 beyond this distance
T_H = 5                                      # neighbour history length (steps)
T_R = 10                                     # planning horizon (steps)
NUM_RAYS = 32                                # LiDAR-like rays over the front 180 degrees
MAX_NEIGHBOURS = 8                           # neighbour histories fed to the model
