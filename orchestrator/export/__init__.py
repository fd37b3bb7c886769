"""The planned controller for the robot: C99 sources with no heap (issue 21)."""
