# An order from radrv's adapter to the low-level dressing controller, with the reason that explains it.
# The controller clamps it to its own envelope and goes compliant once valid_for_s has passed.
std_msgs/Header header    # stamp: when the adapter decided
uint64 seq
string action             # continue, compliant, hri, autonomous or abort
float64 speed_scale       # 1.0 is nominal speed
float64 force_limit_n
float64 valid_for_s
string reason             # human readable: the property, its value and bound
string property           # the property that decided, or empty
float64 value             # its value (NaN: none)
float64 bound             # its bound (NaN: none)
