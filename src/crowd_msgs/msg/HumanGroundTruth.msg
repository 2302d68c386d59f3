# Simulator ground truth for one person (evaluation only: a real robot never sees this).
uint32 track_id               # the id the same person has in tracked_agents
string category               # "aggressive", "normal", "shy", or "random" for a personality drawn from the prior
Pen pen_requested             # the personality asked for
Pen pen_expressed             # the personality the clipped ORCA parameters express (A_pen . x)
OrcaParameters orca           # the parameters it walks with
string motion_model           # "orca" or "learned"
geometry_msgs/Point position  # centre (m), map frame
geometry_msgs/Vector3 velocity  # (m/s), map frame
geometry_msgs/Point goal      # current goal (m), map frame
