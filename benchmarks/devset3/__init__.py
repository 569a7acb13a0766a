"""devset3: a synthetic lettuce-bed world of 3-D leaf meshes (see README.md and world.py)."""
