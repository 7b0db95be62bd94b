# One requirement (H1..H5 and the adapter's what-ifs) checked at the current estimate of one speed mode.
string name
string text
string mode               # the speed mode whose beliefs it was evaluated at: "nominal" or "compliant"
float64 value             # NaN when infinite or undefined
string bound_op           # "", "<", "<=", ">" or ">="
float64 bound             # NaN: no bound
int8 satisfied            # SATISFIED, VIOLATED or UNKNOWN
float64 margin            # distance to the bound, positive when satisfied (NaN: none)
float64 confidence        # posterior probability that the requirement holds (NaN: not computed)
string sensitive_to       # the parameter with the largest |d value / d p|
int8 UNKNOWN = -1
int8 VIOLATED = 0
int8 SATISFIED = 1
