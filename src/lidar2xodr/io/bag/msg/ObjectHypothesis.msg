# vision_msgs/msg/ObjectHypothesis: class name and score.
string class_id
float64 score
