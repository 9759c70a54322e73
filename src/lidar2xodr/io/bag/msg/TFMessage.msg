# tf2_msgs/msg/TFMessage (the ROS 1 type store of rosbags lacks it).
geometry_msgs/TransformStamped[] transforms
