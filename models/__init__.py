"""Data shipped with onoff-cosim: scenario files and the sources of extra plant FMUs."""
