# Progress of the dressing trajectory, from the low-level controller.
std_msgs/Header header
uint32 episode            # dressing attempt, from 0
uint32 segment            # current segment, from 0
uint32 segments           # segments in the trajectory
float64 fraction          # progress within the current segment, 0..1
bool segment_done         # this sample closes the segment
bool complete             # the whole trajectory is done
