"""Constants of the PDM scorers: sampling, the nuPlan Pacifica, and the thresholds of each rule.

Values shared by NAVSIM v1.1 (PDMS) and v2 (EPDMS) come first; the v2-only ones after.
"""

from __future__ import annotations

import numpy as np

# Sampling: 8 poses at 0.5 s in, 41 states at 0.1 s (t = 0 .. 4 s) scored.
DT = 0.1
N_STATES = 41
N_POSES = 8

# The nuPlan Pacifica (rear-axle reference point).
WHEELBASE = 3.089
FRONT, REAR, WIDTH = 4.049, 1.127, 2.297
EGO = {"wheelbase": WHEELBASE, "front": FRONT, "rear": REAR, "width": WIDTH}
HALF_L = (FRONT + REAR) / 2
HALF_W = WIDTH / 2
CENTER_OFFSET = FRONT - HALF_L  # rear axle -> box centre (1.461 m)
EGO_RADIUS = float(np.hypot(HALF_L, HALF_W))

# Collisions and TTC.
EGO_STOPPED = 5e-2  # m/s: collisions while the ego is this slow are not at fault
AGENT_STOPPED = 5e-2  # m/s: nuPlan's is_track_stopped threshold
TTC_MIN_SPEED = 5e-3  # m/s: TTC is not checked at steps where the ego is slower
AHEAD_DEG = 30.0  # nuPlan's is_agent_ahead default
BEHIND_DEG = 150.0  # nuPlan's is_agent_behind default
TTC_STEPS = (0, 3, 6, 9)  # projections by 0, 0.3, 0.6, 0.9 s
STATIC_PENALTY = 0.5  # NC of an at-fault collision with a static object
PROGRESS_THRESHOLD = 5.0  # m: below this best progress, EP = 1

#: Strict bounds: a signal passes when lo < value < hi at every state (v1.1 C and v2 HC).
COMFORT_BOUNDS = {
    "lon_acc": (-4.05, 2.40),
    "lat_acc": (-4.89, 4.89),
    "jerk": (-8.37, 8.37),
    "lon_jerk": (-4.13, 4.13),
    "yaw_rate": (-0.95, 0.95),
    "yaw_acc": (-1.93, 1.93),
}

# NAVSIM v2 (EPDMS).
TTC_LAST_STEP_V2 = 31  # ego steps 0 .. 31 (t <= 3.1 s): the 0.9 s projection stays within 4 s
DDC_WINDOW = 10  # steps: the window sum covers the last 10 steps and the current one
DDC_BOUNDS = (2.0, 6.0)  # m of off-route travel: 1 below the first, 0.5 below the second, else 0
LANE_KEEPING_DEVIATION = 0.5  # m from the route centerline
LANE_KEEPING_STEPS = 20  # consecutive counted steps (2 s) beyond the deviation -> LK = 0
LIGHT_STEPS = 5  # a traffic-light status (2 Hz) holds for 5 simulation steps
#: Two-frame extended comfort: the RMS difference of each signal must be <= its bound.
EXTENDED_COMFORT_BOUNDS = {"acceleration": 0.7, "jerk": 0.5, "yaw_rate": 0.1, "yaw_acc": 0.1}
EC_MAX_GAP = 0.55  # s: the largest gap between two frames that EC pairs
