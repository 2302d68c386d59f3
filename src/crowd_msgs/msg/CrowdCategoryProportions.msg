# Crowd-level (privacy) mode: only the share of each category among the tracked people, never who is who.
std_msgs/Header header
string[] categories       # e.g. ["aggressive", "normal", "shy"]
float64[] proportions     # share of tracked people per category (expected over beliefs), sums to 1; empty crowd gives zeros
uint32 num_tracked        # people the proportions cover
