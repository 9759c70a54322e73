# One Livox point (CustomPoint of livox_ros_driver2, livox_ros_driver, livox_interfaces).
# time of this point relative to CustomMsg.timebase, ns
uint32 offset_time
# position in the LiDAR frame, m
float32 x
float32 y
float32 z
# reflectivity 0-255 (0-150 diffuse, 151-255 retro-reflective)
uint8 reflectivity
# Livox tag: bits 0-1 spatial noise, 2-3 intensity noise confidence, 4-5 return number
uint8 tag
# laser line number
uint8 line
