# How far one joint may be from the trajectory (a path tolerance) or from its last point (a goal
# tolerance). 0 means the server's default; a negative value means no limit.
string name
float64 position      # rad (revolute) or m (prismatic)
float64 velocity      # rad/s or m/s
float64 acceleration  # rad/s^2 or m/s^2
