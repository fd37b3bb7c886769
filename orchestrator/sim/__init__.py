"""Running: the closed loop, the co-simulation master, the Plant protocol and its plants, isolation, observers."""
