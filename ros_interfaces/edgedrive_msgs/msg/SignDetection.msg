# One detected traffic sign. The box is in pixels of the image named by the enclosing
# SignDetections header (frame_id and stamp): x to the right, y down, origin at the top-left
# corner of the top-left pixel.
string class_name  # the sign class, one of edgedrive.signs.SIGN_CLASSES (e.g. "left_turn")
int32 class_id  # its index in edgedrive.signs.SIGN_CLASSES
float32 score  # detector confidence in [0, 1]
float32 x_min  # px
float32 y_min  # px
float32 x_max  # px
float32 y_max  # px
