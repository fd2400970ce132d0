"""calib's model of one run: the run spec and campaigns, packings and blocks, blades, the bond physics, the engine
build, decks and the content-addressed Job of one engine run."""
