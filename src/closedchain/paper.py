"""The claims of Pajaziti & Kopacek (IFAC 1998) that the reproduction is judged against, in one place.

The paper moves the object along a straight line by simple harmonic motion of 0.3 m amplitude while the
critical contact force is held at 40 N, and claims (section 5) position errors of "about 0.5 % of the
magnitude" of the motion and contact-force errors of "only 1.2 % of the desired values".
"""

AMPLITUDE_M = 0.3
"""Amplitude of the paper's straight-line simple harmonic motion [m]."""
POSITION_FRACTION = 0.005
"""The claimed position error as a fraction of the amplitude [-]."""
FORCE_N = 40.0
"""The desired critical contact force [N]."""
FORCE_FRACTION = 0.012
"""The claimed contact-force error as a fraction of the desired force [-]."""

POSITION_CLAIM_M = POSITION_FRACTION * AMPLITUDE_M
"""The claimed position error [m] (1.5 mm)."""
FORCE_CLAIM_N = FORCE_FRACTION * FORCE_N
"""The claimed contact-force error [N] (0.48 N)."""
