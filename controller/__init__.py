"""The paper made executable: design model, intermittent Kalman filter, schedule search, tails, planning."""
