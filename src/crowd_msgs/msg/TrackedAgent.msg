# One person as a people tracker reports it. Pose and twist are in the parent array's header.frame_id.
uint32 track_id                                  # stable while the person stays tracked; may come back after a gap
geometry_msgs/PoseWithCovariance pose            # position (m); orientation = facing direction (yaw, rad); covariance in m^2 / rad^2
geometry_msgs/TwistWithCovariance twist          # linear velocity (m/s) in the header frame, not the body frame; covariance in (m/s)^2
float64 radius_m                                 # body radius (m)
