# What the low-level dressing controller is doing, its own reactive behaviours included.
std_msgs/Header header
string mode               # idle, nominal, compliant, mitigation, hri, autonomous, abort or home
uint32 episode
float64 speed_scale
float64 force_limit_n
uint32 attempt            # failed autonomous recovery attempts within the current snag
string reactive           # the last reactive behaviour that fired: force_limit, pain_slowdown, ...
int64 command_seq         # the radrv command in force (-1: none, or stale)
string envelope           # what the controller clamped of that command, or empty
