# The simulator's ground truth for one step. Frames follow REP 103 (x forward, y left, z up).
std_msgs/Header header
float64 x  # robot position in the world frame, m
float64 y  # m
float64 yaw  # rad, counter-clockwise from the world x axis
float64 cross_track_error_m  # signed distance from the line, m, > 0 when the robot is left of it
float64 heading_error_rad  # robot yaw minus line direction, rad
float64 progress_m  # distance travelled along the line since the start, m
int32 lap  # completed laps
bool line_visible  # whether any of the line's centreline lies inside the line-follower crop
float64 line_x_px  # the label point in crop pixels (edgedrive.contract); NaN if not visible
float64 line_y_px  # crop pixels; NaN if not visible
string world  # world file name
string condition  # rendering condition (lighting, noise) name
