# One DVL ping (marine_acoustic_msgs/msg/Dvl). Field list and constants as upstream:
# apl-ocean-engineering/marine_msgs, acoustic_msgs/msg/Dvl.msg at commit
# 949bdff1c3b5900f49a2ef7cae2bdd064b96bc76 (the package was later renamed
# marine_acoustic_msgs, fields unchanged; see ../../README.md). Comments here are seaspline's.

uint8 DVL_MODE_BOTTOM=1
uint8 DVL_MODE_WATER=2
uint8 DVL_TYPE_PISTON=0
uint8 DVL_TYPE_PHASED_ARRAY=1

# stamp: the time the velocity is valid at (not transmit or receive time).
std_msgs/Header header
uint8 velocity_mode
uint8 dvl_type
# m/s, DVL frame
geometry_msgs/Vector3 velocity
float64[9] velocity_covar
float64 altitude
float64 course_gnd
float64 speed_gnd
uint8 num_good_beams
float32 sound_speed
bool beam_ranges_valid
bool beam_velocities_valid
# beam_unit_vec[i] * range[i] is where beam i hits the bottom, DVL frame
geometry_msgs/Vector3[4] beam_unit_vec
float64[4] range
float32[4] range_covar
float32[4] beam_quality
float32[4] beam_velocity
float32[4] beam_velocity_covar
