# Every hazard detected at one time (the Create 3's /hazard_detection).

std_msgs/Header header
irobot_create_msgs/HazardDetection[] detections
