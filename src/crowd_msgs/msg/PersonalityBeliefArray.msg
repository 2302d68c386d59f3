# Every tracked person's belief after one estimator update.
std_msgs/Header header           # stamp = the tracked-agents stamp the update used
PersonalityBelief[] beliefs
