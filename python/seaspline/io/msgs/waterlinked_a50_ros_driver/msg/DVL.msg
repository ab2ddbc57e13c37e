# The Water Linked A50 ROS 1 driver's velocity report (waterlinked_a50_ros_driver/DVL), as in
# waterlinked/dvl-a50-ros-driver msg/DVL.msg at commit 15ad219a8287aa4ebeffb82ed31742267e0fa0cd
# (the definition the recordings of commit e09ad0ae6ce71740771c78e1550cf252d02a3228 embed).
Header header
# ms since the previous report
float64 time
# m/s, DVL frame (x forward, y right, z down)
geometry_msgs/Vector3 velocity
float64 fom
float64 altitude
DVLBeam[] beams
bool velocity_valid
int64 status
# the JSON protocol's "format"
string form
