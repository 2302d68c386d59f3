# The people a tracker sees at one instant.
std_msgs/Header header   # stamp = time of the observation; frame_id = the frame of every pose and twist (normally "map")
TrackedAgent[] agents    # may be empty; track ids are unique within one message
