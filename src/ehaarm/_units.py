"""Units: the one home of every conversion factor between the units a user reads and writes
(degrees, bar, millimetres) and the SI units the library computes in (rad, Pa, m).

Multiply a value in the named unit by its factor to get SI, divide an SI value by it to get
the named unit: ``q_rad = q_deg * DEG``, ``q_deg = q_rad / DEG``, ``p_bar = p_pa / BAR``.
"""

import math

DEG = math.pi / 180.0
"""One degree [rad]."""
BAR = 1e5
"""One bar [Pa]."""
MM = 1e-3
"""One millimetre [m]."""
P_SCALE = 1e6
"""Not a user's unit: the adaptive solver's pressure unit [Pa]. Pressures ride in its state in
MPa, so that they are of the order of the angles and rates beside them in its error norm."""
