"""Row indices of the packed struct-of-arrays traffic state (shared by the state class and the numba kernels).

The state is three arrays, float64 ``[E, N_FLOAT, V]``, int64 ``[E, N_INT, V]`` and bool ``[E, N_BOOL, V]``;
each named field of :class:`skylane.traffic.TrafficState` is a view of one row. Three arrays instead of
fifteen keep the numba dispatch cost of a slot call small (the single-env case calls it thousands of times/s).
"""

# float64 rows
F_X = 0
F_Y = 1
F_HEADING = 2
F_SPEED = 3
F_TARGET_SPEED = 4
F_TIMER = 5
# sine of the slip angle beta = atan(tan(steering) / 2) commanded by the lane-keeping controller; it is the
# quantity the bicycle model uses, and keeps the kernels free of the tan / atan round trip
F_SIN_BETA = 6
F_ACCELERATION = 7  # last acceleration command, kept as highway-env's ``Vehicle.action``
F_IMPACT_X = 8  # pending impact displacement from the swept collision check, applied at the next step
F_IMPACT_Y = 9
F_DELTA = 10  # IDM velocity exponent of this vehicle when it decides (highway-env randomises it per vehicle)
N_FLOAT = 11

# int64 rows
I_LANE = 0
I_TARGET_LANE = 1
I_SPEED_INDEX = 2
N_INT = 3

# bool rows
B_CRASHED = 0
B_CONTROLLED = 1
B_AUTOPILOT = 2
B_ACTIVE = 3
B_HAS_IMPACT = 4
N_BOOL = 5

FLOAT_FIELDS = (
    "x",
    "y",
    "heading",
    "speed",
    "target_speed",
    "timer",
    "sin_beta",
    "acceleration",
    "impact_x",
    "impact_y",
    "delta",
)
INT_FIELDS = ("lane", "target_lane", "speed_index")
BOOL_FIELDS = ("crashed", "controlled", "autopilot", "active", "has_impact")
