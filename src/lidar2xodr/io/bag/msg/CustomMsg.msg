# Livox point cloud message (CustomMsg of livox_ros_driver2, livox_ros_driver, livox_interfaces).
# Bundled by lidar2xodr so bags without embedded definitions can still be decoded.
std_msgs/Header header
# time of the first point, ns since the Unix epoch
uint64 timebase
# number of points in this message
uint32 point_num
# LiDAR device id
uint8 lidar_id
# reserved
uint8[3] rsvd
CustomPoint[] points
