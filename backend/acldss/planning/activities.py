"""Knee flexion over a gait cycle and a jump, for the activity strains of Figure 3.7.

The engine is driven by flexion alone, the other five coordinates found quasi-statically
(as in passive flexion), so an activity's strains are the passive flexion sweep read at
the activity's angles.  The curves are periodic cubic interpolants through key points:

- gait, level walking at natural cadence: initial contact 5 deg, loading-response peak
  18 deg at 12 %, terminal-stance minimum 5 deg at 40 %, toe off 40 deg at 62 %, swing
  peak 62 deg at 73 %, 30 deg at 87 %, 3 deg at 97 % (normative values as Perry &
  Burnfield 2010, Gait Analysis, ch. 4, and Winter 2009 give them);
- jump, a counter-movement jump through Figure 3.7's postures: stand 5 deg, the lowest
  ("seated") posture 90 deg at 35 %, take-off in extension 8 deg at 60 %, flight 15 deg
  at 75 %, landing absorbed to 55 deg at 85 %, stand again.  A schematic of those
  postures, not a measured curve.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

KEY_POINTS = {
    "gait": ([0, 12, 40, 62, 73, 87, 97, 100], [5, 18, 5, 40, 62, 30, 3, 5], {"HC": 0.0, "TO": 62.0}),
    "jump": ([0, 35, 60, 75, 85, 100], [5, 90, 8, 15, 55, 5], {"ST": 0.0, "SE": 35.0, "JU": 60.0}),
}
SAMPLES = 101  # per cent of the cycle


def flexion_curve(activity: str) -> tuple[np.ndarray, np.ndarray]:
    """Percent of the cycle (0-100) and knee flexion (deg) at each per cent."""
    percent, flexion, _ = KEY_POINTS[activity]
    spline = CubicSpline(percent, flexion, bc_type="periodic")
    t = np.linspace(0.0, 100.0, SAMPLES)
    return t, np.clip(spline(t), 0.0, None)


def events(activity: str) -> dict[str, float]:
    return dict(KEY_POINTS[activity][2])


MAX_FLEXION_DEG = max(max(flexion_curve(a)[1]) for a in KEY_POINTS)
