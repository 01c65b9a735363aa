# A hazard the Create 3 base detected (wire-compatible with iRobot's irobot_create_msgs: same
# package, type name, fields and field types; only the types edgedrive reads are here).
# header.frame_id names the sensor that detected it.

uint8 BACKUP_LIMIT=0
uint8 BUMP=1
uint8 CLIFF=2
uint8 STALL=3
uint8 WHEEL_DROP=4
uint8 OBJECT_PROXIMITY=5

std_msgs/Header header
uint8 type
