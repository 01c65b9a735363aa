# The signs detected in one camera image; header is that image's stamp and frame_id.
std_msgs/Header header
SignDetection[] detections
