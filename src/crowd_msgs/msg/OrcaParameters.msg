# The ORCA (RVO2) parameters a simulated person walks with.
float64 neighbor_dist_m        # ND: neighbours farther than this are ignored (m)
uint32 max_neighbors           # MN: at most this many nearest neighbours are considered
float64 time_horizon_s         # PH: horizon of the agent-agent velocity obstacles (s)
float64 time_horizon_obst_s    # horizon of the obstacle velocity obstacles (s)
float64 radius_m               # R: ORCA (personal space) radius (m), >= the body radius
float64 preferred_speed_mps    # S: length of the preferred velocity (m/s)
float64 max_speed_mps          # speed limit of the LP (m/s), >= preferred_speed_mps
