# vision_msgs/msg/Detection3D (ROS 2 vision_msgs 4.x layout).
std_msgs/Header header
ObjectHypothesisWithPose[] results
BoundingBox3D bbox
# tracking id of the object
string id
