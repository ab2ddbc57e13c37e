# One transducer of waterlinked_a50_ros_driver/DVL, as in waterlinked/dvl-a50-ros-driver
# msg/DVLBeam.msg at commit 15ad219a8287aa4ebeffb82ed31742267e0fa0cd.
int64 id
float64 velocity
# slant range along the beam, m; -1 when the echo was not decoded
float64 distance
float64 rssi
float64 nsd
bool valid
