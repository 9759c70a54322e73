# vision_msgs/msg/ObjectHypothesisWithPose (ROS 2 vision_msgs 4.x layout).
ObjectHypothesis hypothesis
geometry_msgs/PoseWithCovariance pose
