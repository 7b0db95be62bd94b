# Every verdict for one estimate update (for rqt and Foxglove), and the what-if values the adapter uses.
std_msgs/Header header
uint64 estimate_seq
Verdict[] verdicts
string[] what_if_names
float64[] what_if_values
bool confidence_pending   # the same set with confidences follows
string[] outside_region   # parameters whose estimate lies outside the region compile checked
