"""Studies of many runs: Monte Carlo campaigns (executors, resumable store), brute force, energy."""
