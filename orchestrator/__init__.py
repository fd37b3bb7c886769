"""Everything that runs things: scenarios, the co-simulation master, recordings, studies and the CLI."""
