# Ground truth of every simulated person at one step, on its own topic so that nothing else depends on it.
std_msgs/Header header        # stamp = simulation time of the step; frame_id = "map"
uint64 step                   # simulation step index, 0 at start
string scenario               # "room", "ring", "ring3x"
HumanGroundTruth[] humans
