# What the planner did at one step.
std_msgs/Header header
string mode                    # "active", "inactive", "comfort" or "patrol"
float64 cost_total             # cost of the chosen candidate (dimensionless)
float64 cost_goal              # its C_goal share, weighted
float64 cost_collision         # its C_coll share, weighted
float64 cost_active            # its C_active share, weighted (negative = entropy is expected to drop)
float64 cost_walls             # its wall-clearance share, weighted
float64 cost_coverage          # its C_cover share, weighted (0 unless w_coverage > 0)
float64 w_active               # information weight used at this step
uint32 num_candidates          # K candidate curves scored
uint32 num_humans_considered   # humans rolled out
float64 compute_time_s         # wall time of this planning step (s)
bool over_budget               # true when compute_time_s exceeded the step budget
bool inputs_late               # lock-step: planned without this stamp's tracks or beliefs (beliefs_wait_s ran out)
int64 sought_id                # the track id the carrot was steered to (active mode's seek), -1 for the goal's own carrot
bool exploring                 # the carrot was steered to the coverage map's best cell to look for people not in view (seek_explore)
bool evaded                    # the command was replaced by the evasive step: someone's course came within contact soon (evade_within_s)
