"""The fifth independent development world: a ray-marched 2.5-D height field of a lettuce bed."""
