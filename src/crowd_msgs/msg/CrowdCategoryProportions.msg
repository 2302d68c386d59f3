# Crowd-level (privacy) mode: only the share of each category among the tracked people, never who is who.
std_msgs/Header header
string[] categories       # e.g. ["aggressive", "normal", "shy"]
float64[] proportions     # share of the scored people per category (expected over beliefs), sums to 1; empty crowd gives zeros;
                          # empty (num_tracked 0) when privacy mode withholds a crowd below its min_crowd_size
uint32 num_tracked        # scored people the proportions cover (a person not yet scored has no category)
