# vision_msgs/msg/BoundingBox3D: box centre pose and size (x length, y width, z height), m.
geometry_msgs/Pose center
geometry_msgs/Vector3 size
