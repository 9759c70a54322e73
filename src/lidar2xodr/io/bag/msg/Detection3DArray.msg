# vision_msgs/msg/Detection3DArray (ROS 2 vision_msgs 4.x layout).
std_msgs/Header header
Detection3D[] detections
